"""Developer and user tools of triflex that are not nodes.

This package lives at the top of the repository and is not installed by
colcon: the launcher (:mod:`triflex_bringup.processes`), the repository's paths
(:mod:`triflex_bringup.paths`) and the benchmark.  Import it with the repository root
on ``sys.path`` (the tests' ``conftest.py`` and the scripts do that).
"""
