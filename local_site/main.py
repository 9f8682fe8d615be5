"""``telemap local``: run the local site (the operator's robot) as one process."""

from telemap.runner import add_arguments_for, run_for

add_arguments = add_arguments_for("local")
run = run_for("local")
