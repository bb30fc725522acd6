"""LinuxCNC headless, in a world of its own: :mod:`derive.headless.world` (the private namespaces,
/tmp and module folder, and building a module without installing it) and the command
``python -m derive.headless`` (:mod:`derive.headless.cli`) that runs a configuration in one."""
