"""Evaluation of policies of every kind on the suite's seeded worlds: names, sweeps, statistics,
results files and the suite itself (the command is :mod:`training.evaluate`)."""
