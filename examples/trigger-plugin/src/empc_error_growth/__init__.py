"""An eMPC trigger-policy plugin: solve when the tracking error grew, or every K steps.

``spec`` is what the entry point names (light: pydantic only); ``policy`` is the policy itself,
imported only when a run builds it.
"""
