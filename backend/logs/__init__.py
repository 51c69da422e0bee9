"""Recorded runs: our JSON Lines log, and readers for public laser logs."""
