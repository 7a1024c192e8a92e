"""soarbench: resource-constrained RL for soaring gliders.

A reproduction of Chung, Lawrance & Sukkarieh, "Learning to soar" (IJRR 2015).
"""

__version__ = "0.1.0"
