"""Benchmarks of the distributed loop against the transport's own limit.

``scripts/benchmark.sh`` (``python -m tools.benchmark``) measures, in one run on this machine:

* the transport limit (:mod:`~tools.benchmark.transport`): a bare rclpy ping-pong (JointState
  out, TwistStamped back: the message pair of the control loop) in one process and across two,
  with the SingleThreadedExecutor and the EventsExecutor (driven by ``spin_once``);
* the bare message pattern of one lockstep step (:mod:`~tools.benchmark.pattern`), in one
  process and across five, with message objects and as raw CDR (the nodes' way), and the
  lockstep step over the raw one round by round;
* where the one-process step's time goes (``profile``, :mod:`~tools.benchmark.profiling`):
  cProfile's top entries;
* lockstep throughput of the full system (:mod:`~tools.benchmark.system`: simulator, three
  agents, monitor), all in one process and as five processes, as a multiple of the fastest
  round trip of the same kind;
* the recorder's cost: the five-process lockstep step with and without it (``recorder``), and
  the user's ``scripts/run.sh`` with its bag against ``--no-bag``, cut into start, stepping and
  end from the nodes' logs (``runs``);
* discovery as ``ros2 param set`` meets it (:mod:`~tools.benchmark.discovery`): how long fresh
  participants take to find a running formation's parameter service, against one bare node;
* the free-running loop at 100 Hz and 1 kHz: achieved rate, period jitter, command age;
* the centralised reference and the batch integrator against a per-sample loop over scipy's
  ``solve_ivp`` (:mod:`~tools.benchmark.numeric`);
* the cost per step with 1, 4 and 16 formations in one graph;
* resident memory of each node process over a long lockstep run;
* with ``--sizes``, the cost against size (:mod:`~tools.benchmark.size`): rings of n agents,
  in one process and as processes, against the raw bare pattern of n agents;
* across hosts (:mod:`~tools.benchmark.hosts`, root only): the round trip between two network
  namespace hosts and the lockstep step with one node on each of five, against that round trip
  and the same-machine one;
* optionally the core figures of an older git revision (:mod:`~tools.benchmark.before_after`).

Every timing is printed with its baseline and ratio and written to ``<out>/benchmark.json`` and
``<out>/benchmark.md`` (:mod:`~tools.benchmark.report`).  A benchmark measures; it asserts
nothing.
"""
