"""nashteam coordinator."""
