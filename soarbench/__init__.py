"""soarbench: resource-constrained RL for soaring gliders (Chung, Lawrance & Sukkarieh, IJRR 2015)."""

__version__ = "0.1.0"
