"""pytest plugin (entry point ``pytest11: sdab``): certification inside users' test suites.

Filled in by the certification work (issue 6); until then it registers nothing.
"""
