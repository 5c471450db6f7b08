"""nashteam shared core: world model, game, solvers, messages and keys."""
