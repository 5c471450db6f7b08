"""nashteam agent."""
