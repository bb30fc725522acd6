"""The conventions every stage shares: the status every generated function returns
(:mod:`.status`), the command line's exit statuses and its one error type for bad input
(:mod:`.errors`), every tolerance (:mod:`.tolerances`) and the range where each number a user
gives is meaningful in double (:mod:`.ranges`)."""
