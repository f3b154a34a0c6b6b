"""The Fetchwise web service: stored planning sessions, background workers
and the REST API v1 around the planner (which knows nothing of it)."""
