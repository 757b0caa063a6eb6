"""Running: renderer files, the runner that drives targets and the judge, the sandbox for
external programs, and the results it saves."""
