"""``telemap remote``: run the remote site (the robot in the remote workspace) as one process."""

from telemap.runner import add_arguments_for, run_for

add_arguments = add_arguments_for("remote")
run = run_for("remote")
