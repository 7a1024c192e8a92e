# The starting guesses (DECISION) of the initial run, before `soarbench fit-hypers`: the schema's
# GPConfig defaults (soarbench/config.py), their only home.
name: default
