"""Developer tools of triflex: the benchmark, the reproduction, the studies, the docs
generators and the namespace hosts.

This package lives at the top of the repository and is not installed by colcon; the
user's commands are in the installed ``triflex_bringup``.  It is imported with the
repository root as the first entry of the module path: ``python -m tools.<module>`` from
the root (what ``scripts/reproduce.sh``, ``analysis.sh`` and ``benchmark.sh`` do), or
pytest with ``pythonpath = .`` (``pytest.ini``).
"""
