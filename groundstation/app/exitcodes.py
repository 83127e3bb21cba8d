"""Exit codes of the ``gcs`` command, one place for every subcommand (README "Missions")."""

EXIT_OK = 0
EXIT_INTERNAL = 1  # a bug: the message names the exception
EXIT_BAD_INPUT = 2  # a bad mission, option, world or file
EXIT_NO_LINK = 3  # no heartbeat in time, or the link could not be opened
EXIT_ABORTED = 4  # the flight was aborted (safety, a refused command, Ctrl-C mid-flight)
EXIT_INTERRUPTED = 130  # Ctrl-C before or between flights (128 + SIGINT)
