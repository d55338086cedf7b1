"""Moves: input shaping, feedforward, two-degree-of-freedom rules, planning within a budget."""
