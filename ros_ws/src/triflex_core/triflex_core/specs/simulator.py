"""Parameter specs of the simulator and the monitor, as plain data (no ROS).

The same :class:`~triflex_core.specs.agent.ParamSpec` as the agent's; see that module.  Every
simulator and monitor parameter is fixed once the node runs (``read_only``): the world they
describe exists from t = 0, and the monitor's bands and files belong to the whole run.
:data:`NODE_SPECS` maps each node of a formation to its specs, for the scenario tools and
``tools/gen_param_docs.py``.
"""

from __future__ import annotations

import math

from triflex_core.control import MAX_DISTANCE
from triflex_core.kinematics import HOLONOMIC, KINEMATICS
from triflex_core.specs.agent import (AGENT_SPECS, MAX_LIMIT, MAX_LOOKAHEAD, ParamSpec,
                                      by_name, graph_specs)

__all__ = ['SIM_SPECS', 'MONITOR_SPECS', 'NODE_SPECS', 'fixed']

NAN = math.nan
SEED = (0, 2**31 - 1)


def fixed(*args, **kwargs) -> ParamSpec:
    """Return a :class:`ParamSpec` that is read-only once the node runs."""
    return ParamSpec(*args, read_only=True, **kwargs)


SIM_SPECS = tuple(ParamSpec(**{**s.__dict__, 'read_only': True})
                  for s in graph_specs('the simulator senses and moves them all')) + (
    fixed('mode', 'lockstep', '', 'lockstep: wait for every command of a step; '
          'free: step on a timer with the latest commands', choices=('lockstep', 'free')),
    fixed('dt', 0.01, 's', 'Integration step (simulated time per step)', bounds=(1e-6, 1.0)),
    fixed('rate_hz', 100.0, 'Hz', 'Steps per wall-clock second in free mode',
          bounds=(0.1, 10000.0)),
    fixed('duration', 0.0, 's', 'Simulated time after which stepping stops; 0 for no limit',
          bounds=(0.0, 1e9)),
    fixed('initial_positions', [-20.0, 10.0, 0.0, 0.0, 5.0, 12.0], 'm',
          'World positions x1 y1 .. xn yn at t = 0 (two per agent)', bounds=(-1e6, 1e6),
          per='xy', broadcast=False),
    fixed('frame_mode', 'random', '', "Agents' local frames: random (drawn from frame_seed), "
          'given (frame_rotation_deg, frame_translation) or identity',
          choices=('random', 'given', 'identity')),
    fixed('frame_seed', 1, '', 'Seed of the random local frames (rotation uniform in '
          '(-180, 180] deg, translation uniform in [-50, 50] m per axis)', bounds=SEED),
    fixed('frame_rotation_deg', [0.0], 'deg',
          'Rotation of each agent frame from the world (frame_mode given)',
          bounds=(-360.0, 360.0), per='agent'),
    fixed('frame_translation', [0.0, 0.0], 'm',
          'Translation tau_i of each agent frame, x1 y1 .. xn yn (frame_mode given)',
          bounds=(-1e6, 1e6), per='xy'),
    fixed('robot_models', [HOLONOMIC], '', 'Robot of each agent: holonomic (a point, '
          "p' = u) or unicycle (axle centre and heading; its position is the point "
          "robot_lookahead ahead of the axle, its frame its body frame; docs/robots.md); "
          "each must be that agent's kinematics", choices=KINEMATICS, per='agent'),
    fixed('robot_lookahead', [0.2], 'm', 'Unicycles: distance l of the controlled point '
          "ahead of the axle centre (each must be that agent's lookahead)",
          bounds=(0.0, MAX_LOOKAHEAD), open_low=True, per='agent'),
    fixed('initial_headings_deg', [NAN], 'deg', 'Unicycles: headings at t = 0 '
          '(counter-clockwise from the world x axis); nan: drawn uniform in [-180, 180) deg '
          'from heading_seed', bounds=(-360.0, 360.0), allow_nan=True, per='agent'),
    fixed('heading_seed', 1, '', 'Seed of the headings initial_headings_deg leaves nan',
          bounds=SEED),
    fixed('sensed_point', 'controlled', '', "What a unicycle's sensor sees of a unicycle "
          'neighbour: controlled (its controlled point: the law is exact) or axle (its axle '
          "centre, from the robot's own axle centre: the formation ends within 2 l of the "
          'target, docs/robots.md)', choices=('controlled', 'axle')),
    fixed('robot_max_speed', [0.0], 'm/s', 'Physics: each robot moves at most this fast '
          '(holonomic |u|, unicycle |v|; a faster command is scaled down, its direction or '
          'curvature kept); 0 for no limit', bounds=(0.0, MAX_LIMIT), per='agent'),
    fixed('robot_max_turn_rate', [0.0], 'rad/s', 'Physics: each unicycle turns at most '
          'this fast (|omega|, curvature kept); 0 for no limit', bounds=(0.0, MAX_LIMIT),
          per='agent'),
    fixed('range_noise_std', 0.0, 'm', 'Std. dev. of Gaussian range noise', bounds=(0.0, 1e3)),
    fixed('bearing_noise_std_deg', 0.0, 'deg', 'Std. dev. of Gaussian bearing noise',
          bounds=(0.0, 180.0)),
    fixed('range_bias', [0.0], 'm',
          'Constant range bias of each measured (agent, neighbour) pair, agent by agent, its '
          'neighbour before it first: for three agents 1->2, 2->1, 2->3, 3->2 '
          '(eqs. ukib, ukjb)', bounds=(-1e3, 1e3), per='pair'),
    fixed('noise_seed', 0, '', 'Seed of the sensor noise', bounds=SEED),
    fixed('publish_clock', True, '', 'Publish /clock (one simulator per ROS graph should; '
          'without any /clock, agents on use_sim_time stay at t = 0 and drop measurements '
          'stamped more than max_future ahead)'),
    fixed('clock_period', 0.05, 's', 'Simulated time between /clock messages (0: every step); '
          'the nodes on simulated time only need it for their stamp checks, so '
          "keep it well below the agents' max_future (their watchdogs run on steady time)",
          bounds=(0.0, 10.0)),
    fixed('wait_for_monitor', True, '', 'Start only once ground_truth has a subscriber'),
    fixed('start_timeout', 0.0, 's', 'Wall seconds the start may wait for the agents and the '
          'monitor; when they pass, the simulator logs who it still waits for and ends with '
          'exit status 4; 0: no limit', bounds=(0.0, 1e6)),
    fixed('gate_report', '', '', "The secure hub's gate report (JSON, written by "
          'triflex_bringup.gate: what each certificate sent that its roles do not allow); its '
          "refusals go into the diagnostics by certificate name ('' none: scripts/node.sh "
          'sets it behind the gate)'),
    fixed('waiting_report', 5.0, 's', 'Steady seconds between two lines naming who the start '
          'still waits for (each agent whose links have no peer, the monitor)',
          bounds=(0.1, 3600.0)),
    fixed('resend_after', 1.0, 's', 'Lockstep: wall time without progress after which the '
          "step's measurements are sent again", bounds=(0.01, 3600.0)),
    fixed('lockstep_timeout', 5.0, 's', 'Lockstep: wall time a step waits for an agent before '
          'it proceeds with that agent held still (zero command); the agent still gets its '
          'measurements and rejoins when it answers one sent within this time; 0: wait for '
          'ever.  5 s: a dead agent pauses the run for seconds, never for ever, and a healthy '
          'agent on a loaded machine (its message lost and resent every resend_after = 1 s, its '
          'process short of CPU for a while) is not declared dead', bounds=(0.0, 3600.0)),
    fixed('link_qos', 'auto', '', 'QoS of range_bearing and cmd_vel: auto (the mode\'s: '
          'reliable in lockstep, sensor_data in free mode), reliable, or sensor_data (best '
          'effort, keep last 1; free mode only); the agents\' link_qos must be the same',
          choices=('auto',) + next(s.choices for s in AGENT_SPECS if s.name == 'link_qos')),
    fixed('command_timeout', 1.0, 's', 'Free mode: an agent whose newest command is older '
          'than this (simulated time) is treated as stopped; 0 disables', bounds=(0.0, 3600.0)),
    fixed('drop_probability', 0.0, '', 'Probability that a measurement message is lost '
          '(seeded by link_seed)', bounds=(0.0, 0.99)),
    fixed('delay_steps', 0, 'steps', 'Steps by which every measurement arrives late (it '
          'carries the stamp of the step it was taken at)', bounds=(0, 100000)),
    fixed('link_seed', 0, '', 'Seed of the message losses', bounds=SEED),
    fixed('stats_file', '', '', 'Write step timing and command ages (JSON) here at the end; '
          'empty: do not record'),
)

_AGENT = by_name(AGENT_SPECS)

MONITOR_SPECS = tuple(ParamSpec(**{**s.__dict__, 'read_only': True})
                      for s in graph_specs('the monitor logs them all')) + (
    fixed('scenario', '', '', 'Name of the scenario, for the summary'),
    ParamSpec(**{**_AGENT['law'].__dict__, 'read_only': True, 'description':
                 "The agents' law (theirs: the paper's three give the columns e1 e2 d3 e3 "
                 'angle_deg, the others one error per link, one angle per corner and the '
                 'shape error; docs/formations.md)'}),
    ParamSpec(**{**_AGENT['vertices'].__dict__, 'read_only': True, 'description':
                 "The agents' desired shape (distance and scale_free laws), x1 y1 .. xn yn"}),
    fixed('shape_check', '', '', "The stability check's verdict on the desired shape, for the "
          'summary (scripts/run.sh sets it; empty: not checked)'),
    fixed('d1', 30.0, 'm', 'Desired length of link z1', bounds=(0.0, MAX_DISTANCE),
          open_low=True),
    fixed('d2', 10.0, 'm', 'Desired length of link z2', bounds=(0.0, MAX_DISTANCE),
          open_low=True),
    fixed('target_angle_deg', NAN, 'deg', 'Angle from z1 to z2 that defines the third side '
          'd3 (and e3)', bounds=(-180.0, 180.0), allow_nan=True),
    fixed('expect_e1', NAN, 'm', 'Expected final e1 for convergence', bounds=(-1e4, 1e4),
          allow_nan=True),
    fixed('expect_e2', NAN, 'm', 'Expected final e2 for convergence', bounds=(-1e4, 1e4),
          allow_nan=True),
    fixed('expect_angle_deg', NAN, 'deg', 'Expected final inter-angle for convergence',
          bounds=(-180.0, 180.0), allow_nan=True),
    fixed('expect_speed', NAN, 'm/s', 'Expected final formation speed for convergence',
          bounds=(0.0, 1e4), allow_nan=True),
    fixed('tolerance_m', 0.01, 'm', 'Convergence band of e1 and e2', bounds=(1e-12, 1e4)),
    fixed('tolerance_angle_deg', 0.1, 'deg', 'Convergence band of the inter-angle',
          bounds=(1e-12, 180.0)),
    fixed('tolerance_speed', 0.01, 'm/s', 'Convergence band of the speed',
          bounds=(1e-12, 1e4)),
    fixed('wait_for_recorder', False, '', 'Read ground_truth (which lets the simulator '
          'start) only once a node named recorder reads metrics and lists metrics, '
          'ground_truth, /clock and every agent\'s range_bearing and cmd_vel on '
          'recorder/matched (its reader matched too), so that a bag of the run holds every '
          'message from the first step; scripts/run.sh sets it when it records'),
    fixed('headings', False, '', "Write each robot's heading (from the ground truth's "
          'orientations) to the CSV as psi1_deg, psi2_deg, psi3_deg and draw it; set it when '
          'a unicycle is in the run'),
    fixed('hold_time', 2.0, 's', 'How long the errors must stay in band to call it converged',
          bounds=(0.0, 1e6)),
    fixed('start_timeout', 0.0, 's', 'Wall seconds the monitor may wait for its first ground '
          'truth; when they pass, it logs what it saw of the simulator and ends with exit '
          'status 4 (max_time is simulated time: without a first sample it never comes); 0: '
          'no limit', bounds=(0.0, 1e6)),
    fixed('max_time', 300.0, 's', 'Simulated time after which the run ends unconverged',
          bounds=(0.0, 1e9)),
    fixed('log_period', 10.0, 's', 'Simulated time between progress lines', bounds=(0.0, 1e9)),
    fixed('output_dir', '', '', 'Folder of metrics.csv and summary.json; empty: no files'),
    fixed('exit_on_done', True, '', 'End the process once the summary is written'),
)

#: The specs of each kind of node in a formation.
NODE_SPECS = {'simulator': SIM_SPECS, 'agent': AGENT_SPECS, 'monitor': MONITOR_SPECS}
