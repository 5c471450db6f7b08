"""nashteam worldsim."""
