"""Plugins of the plugin tests, installed by ``tests/plugins/conftest.py`` (never by pip).

Entry points (``ENTRY_POINTS`` in the conftest): one learned plugin that works
(``count_learner``) and one of each way a plugin can be broken.
"""
