"""One router module per resource; each is thin and delegates queries to ``backend.store``."""
