"""The command line's commands, one module each: ``parser(sub)`` adds its options, ``run(args,
geo)`` turns them into typed settings, calls the domain functions and prints; heavy modules are
imported inside ``run`` so that ``--help`` and option errors answer at once."""

from . import (
    calibrate,
    check,
    dk,
    dynamics,
    figures,
    linuxcnc,
    optimize,
    regenerate,
    simulate,
    table1,
    verify,
    workspace,
)

# in the order `python -m derive --help` lists them
COMMANDS = (
    regenerate,
    check,
    figures,
    table1,
    workspace,
    simulate,
    dk,
    optimize,
    calibrate,
    linuxcnc,
    dynamics,
    verify,
)
