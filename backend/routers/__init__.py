"""One router module per resource; each is thin: it reads through ``db.queries``, writes through
``db.queue`` and shapes bodies with ``backend.responses``."""
