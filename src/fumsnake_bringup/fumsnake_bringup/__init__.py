"""Bring-up of the whole FUM-Snake 5: launch files and their parameter files."""
