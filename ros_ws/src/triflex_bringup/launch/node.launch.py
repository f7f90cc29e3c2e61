"""One triflex node under ``ros2 launch``: what ``scripts/node.sh`` starts on one robot.

    ros2 launch triflex_bringup node.launch.py role:=agent id:=2 [scenario:=fig4_triangle]
        [out:=DIR] [clock:=sim|wall]

``role`` is ``simulator``, ``agent``, ``monitor`` or ``relay`` (``id`` the agent's number for
an agent or a relay).  The inputs are checked as ``scripts/node.sh`` checks them (nothing
starts on a problem); the monitor gets a run folder (``out``, default a fresh
``runs/<scenario>-<time>-<pid>``).  The node runs on the environment's ``ROS_DOMAIN_ID`` and
network set-up, with the command line of ``scripts/node.sh`` (node name, parameter file,
agent id, clock, link QoS).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from triflex_bringup import node, paths, processes, run
from triflex_bringup.cli import say

ARGUMENTS = (
    ('role', 'agent', 'simulator, agent, monitor or relay'),
    ('id', '1', "the agent's number (agent, relay)"),
    ('scenario', 'fig4_triangle', 'a shipped scenario or the path of a parameter file'),
    ('out', '', "the monitor's new run folder"),
    ('clock', 'sim', "an agent's or the monitor's clock: sim (/clock) or wall"),
    ('allow_unstable', 'false', 'start even if the desired shape is not stable'),
)


def _node(context):
    """Check the inputs and make the one Node action (an OpaqueFunction)."""
    given = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    try:
        role = node.role_name(given['role'], given['id'] if given['role'] in ('agent', 'relay')
                              else None)
    except ValueError as exc:
        raise RuntimeError(str(exc)) from None
    out = given['out'] or None
    problem = node.option_problem(role, out, (), given['clock'])
    if problem:
        raise RuntimeError(problem)
    allow = given['allow_unstable'].strip().lower() in ('true', '1', 'yes')
    checked = run.check_inputs(given['scenario'], 1.0, out, allow)
    if isinstance(checked, int):
        raise RuntimeError(f"the scenario {given['scenario']!r} or an input was refused "
                           '(the lines above); nothing was started')
    name, yaml = checked
    problem = node.size_problem(role, yaml)
    if problem:
        raise RuntimeError(problem)
    run_dir, env = None, {}
    if role == 'monitor':
        run_dir = run.claim_run_folder(name, yaml, out)
        if run_dir is None:
            raise RuntimeError('no run folder (the line above); nothing was started')
        yaml, env = run_dir / 'scenario.yaml', {'ROS_LOG_DIR': str(run_dir / 'ros_log')}
        say(f'[triflex] {role}: run folder {run_dir}')
    argv = processes.node_command(role, yaml, run_dir, sim_time=given['clock'] == 'sim')
    package, executable = paths.EXECUTABLES[paths.kind(role)]
    return [Node(package=package, executable=executable, name=role, exec_name=role,
                 ros_arguments=argv[4:],
                 output='screen', additional_env=env)]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default,
                                                    description=text)
                              for name, default, text in ARGUMENTS]
                             + [OpaqueFunction(function=_node)])
