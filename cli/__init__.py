"""The magslam-warp command line (typer). Only this package touches argv, stdout and exit codes."""
