"""Test helper: the five triflex nodes of a scenario in one process.

The nodes (the simulator, one agent per agent of its graph, the monitor) read the
scenario's YAML exactly as the processes of
scripts/run.sh do (``--params-file``), and ``overrides`` change single
parameters per node: ``Formation(ctx, yaml, simulator={'dt': 0.02})``.
"""

import time

from rclpy.parameter import Parameter

from triflex_agents.agent_node import AgentNode
from triflex_ros.runner import make_executor
from triflex_sim.nodes.monitor_node import MonitorNode
from triflex_sim.nodes.sim_node import SimulatorNode


def _params(values):
    return [Parameter(k, value=v) for k, v in (values or {}).items()]


class Formation:
    """Simulator, agents 1 .. n (the simulator's ``agents``) and monitor on one executor."""

    def __init__(self, context, yaml_path, simulator=None, agents=None, agent2=None, monitor=None,
                 namespace=''):
        args = ['--ros-args', '--params-file', str(yaml_path)]
        kw = dict(context=context, cli_args=args, namespace=namespace)
        self.context = context
        self.sim = SimulatorNode(parameter_overrides=_params(simulator), **kw)
        self.agents = []
        for i in self.sim.agents:
            # the simulator's link QoS, as the launcher gives it (processes.link_qos)
            values = dict({'link_qos': self.sim.link_qos}, **(agents or {}), agent_id=i,
                          use_sim_time=True)
            if i == 2:
                values.update(agent2 or {})
            self.agents.append(AgentNode(f'agent{i}', parameter_overrides=_params(values), **kw))
        self.monitor = MonitorNode(
            parameter_overrides=_params(dict(monitor or {}, use_sim_time=True)), **kw)
        self.nodes = [self.sim, *self.agents, self.monitor]
        self.executor = make_executor(context)
        for n in self.nodes:
            self.executor.add_node(n)

    def spin_until(self, future, timeout_sec):
        """Spin until ``future`` is done or ``timeout_sec`` of wall time pass."""
        deadline = time.monotonic() + timeout_sec
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return future.done()

    def run(self, timeout_sec=50.0):
        """Run until the monitor's summary; return it (asserting it came)."""
        assert self.spin_until(self.monitor.done, timeout_sec), (
            f'no summary within {timeout_sec} s wall; sim at step {self.sim.step}, '
            f'last metrics {self.monitor.last}')
        return self.monitor.summary

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        for n in self.nodes:
            n.destroy_node()
