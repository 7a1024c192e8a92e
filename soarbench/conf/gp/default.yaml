# The starting guesses (DECISION; docs/design.md section 2) of the initial run, before
# `soarbench fit-hypers`: the schema's GPConfig defaults (soarbench/config.py), their only home.
name: default
