"""Parameter specs of the recorder, as plain data (no ROS); see :mod:`.simulator`.

Kept apart from :data:`triflex_core.specs.simulator.NODE_SPECS`: the recorder is not a node of the
formation's scenario (a scenario's sections do not set it), and ``scripts/run.sh`` starts it
with ``output_dir`` and ``link_qos`` only; it reads the formation's graph (``agents``,
``topology``: :func:`triflex_core.specs.agent.graph_specs`) from the scenario's ``/**``
values, as every node of the formation does.
"""

from __future__ import annotations

from triflex_core.specs.agent import LINK_QOS_KINDS, graph_specs
from triflex_core.specs.simulator import fixed

__all__ = ['RECORDER_SPECS']

RECORDER_SPECS = graph_specs('the recorder') + (
    fixed('output_dir', '', '', 'Folder of the bag: <output_dir>/bag (bag-1... if it exists); '
          'empty: the working directory'),
    fixed('discovery_period', 0.2, 's', 'Wall time between two looks for new topics',
          bounds=(0.01, 60.0)),
    fixed('depth', 100000, 'messages', "History depth of each topic's reader: messages that "
          'may wait in DDS while the recorder is short of CPU (memory is taken as they come)',
          bounds=(1, 10000000)),
    fixed('buffer', 200000, 'messages', 'Messages received and held before they are written '
          'while messages keep coming (they are written at once when none is waiting)',
          bounds=(1, 10000000)),
    fixed('niceness', 19, '', 'Scheduling niceness every thread of the recorder takes at start '
          '(Linux nice, 0: as started; 19: the lowest priority): on a machine short of cores it '
          "leaves the CPU to the formation's nodes (the lockstep step with the recorder against "
          'without, same benchmark run: 1.36 x at 0, 1.09 x at 19); its deep readers cover the '
          'lag, and the run checks the bag for missing steps',
          bounds=(0, 19)),
    fixed('link_qos', '', '', "The links' QoS in this run (range_bearing and cmd_vel; "
          "scripts/run.sh sets it from the scenario's mode): their readers are made for it "
          'at start, before any publisher is seen, so no link sees an incompatible reader; '
          'empty: reliable until the publishers are seen, then what they offer',
          choices=('',) + LINK_QOS_KINDS),
    fixed('drain_time', 0.3, 's', 'On SIGINT or SIGTERM: the bag is closed once no message '
          'has come for this long (wall time), at most 10 s after the signal',
          bounds=(0.0, 10.0)),
)
