"""The ``empc`` command line: ``main`` (the console script) and one module per subcommand.

The top of the import graph: nothing else in the project imports from here
(tests/test_import_rules.py).
"""
