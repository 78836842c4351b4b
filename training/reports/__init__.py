"""Reports of an evaluation: the markdown report with its figures, and the README tables."""
