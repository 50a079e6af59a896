# Sourced (with $root set) by the scripts that start the stack's Python processes: byte code
# once, in PYTHONPYCACHEPREFIX (.ws/pycache unless the caller chose a folder; never beside the
# sources or in the venv, which uv installs without it). This host's environment sets
# PYTHONDONTWRITEBYTECODE: without this each of the stack's ten processes compiles all it
# imports at every start (2.6 s of CPU each, 1.1 s compiled), which starves the bus loop in a
# run's first seconds. The warm-up (scripts/lib/workspace.py) compiles the nodes' imports into
# that folder once.
unset PYTHONDONTWRITEBYTECODE
export PYTHONPYCACHEPREFIX="${PYTHONPYCACHEPREFIX:-$root/.ws/pycache}"
