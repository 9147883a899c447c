"""
ROS fixtures: a fresh rclpy context per test, bounded spinning, and child-process hygiene.

Every spin has a timeout (a blocked spin cannot be interrupted by pytest-timeout). Node
processes started by tests are tracked and killed in teardown, so no orphan survives a
failing test.
"""

import os
import signal
import subprocess
import sys
import time

import pytest


def _worker_domain():
    # `make test` runs the suite on two pytest-xdist workers: each gets a DDS domain of its
    # own (node processes inherit it), so the nodes of one worker's test never see the other
    # worker's (a second writer on a topic, or samples of another run). Set before any rclpy
    # context exists: this module is imported first in each worker.
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    if worker.startswith('gw'):
        base = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
        os.environ['ROS_DOMAIN_ID'] = str((base + 50 * (int(worker[2:]) + 1)) % 101)


_worker_domain()

NODE_MODULES = {
    'controller': 'hydro_force_control.ros.nodes.controller_node',
    'plant': 'hydro_force_control.ros.nodes.plant_node',
    'deadtime_relay': 'hydro_force_control.ros.nodes.deadtime_relay_node',
}


@pytest.fixture
def ros():
    """Yield a helper bound to a fresh rclpy context and a SingleThreadedExecutor."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    context = Context()
    rclpy.init(context=context)
    helper = RosHelper(context, SingleThreadedExecutor(context=context))
    try:
        yield helper
    finally:
        for node in helper.nodes:
            helper.executor.remove_node(node)
            node.destroy_node()
        helper.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)


class RosHelper:
    """Create nodes in the test's context and spin them with timeouts."""

    def __init__(self, context, executor):
        self.context = context
        self.executor = executor
        self.nodes = []

    def add(self, node):
        """Add a node to the executor (and destroy it at teardown); return it."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name):
        """Create a plain helper node."""
        from rclpy.node import Node
        return self.add(Node(name, context=self.context))

    def spin_for(self, seconds):
        """Spin for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate, timeout=5.0):
        """Spin until ``predicate()`` is true or ``timeout`` s pass; return its last value."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = predicate()
            if value:
                return value
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()


class NodeProcesses:
    """Start node executables as child processes; stop them all at teardown."""

    def __init__(self, tmp_path):
        self.tmp_path = tmp_path
        self.children = []

    def start(self, executable, *ros_args, extra_env=None):
        """Start ``python -m <node module> --ros-args ...``; return the Popen."""
        env = os.environ.copy()
        env.update(extra_env or {})
        log = open(self.tmp_path / f'{executable}-{len(self.children)}.log', 'w+')
        proc = subprocess.Popen(
            [sys.executable, '-m', NODE_MODULES[executable], '--ros-args', *ros_args],
            env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        proc.log = log
        self.children.append(proc)
        return proc

    @staticmethod
    def output(proc):
        """Return what the child printed so far."""
        proc.log.flush()
        proc.log.seek(0)
        return proc.log.read()

    @staticmethod
    def stop(proc, sig=signal.SIGINT, timeout=10.0):
        """Send ``sig`` and return the exit code (kill -9 after ``timeout``)."""
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)
        return proc.returncode

    def stop_all(self):
        """Stop every child still running."""
        for proc in self.children:
            self.stop(proc)
            proc.log.close()


@pytest.fixture
def processes(tmp_path):
    """Yield a :class:`NodeProcesses`; every child is stopped at teardown."""
    procs = NodeProcesses(tmp_path)
    try:
        yield procs
    finally:
        procs.stop_all()


# ---------------------------------------------------------------- the fault campaign
def pytest_collection_modifyitems(items):
    """Mark the tests of the fault campaign (test/fault_campaign.py) with ``fault``."""
    from fault_campaign import case_of
    for item in items:
        if case_of(item.nodeid) is not None:
            item.add_marker(pytest.mark.fault)


_OUTCOMES = {}


def pytest_runtest_logreport(report):
    """Keep each fault case's outcome for ``make faults`` (its setup, call and teardown)."""
    import os
    if not os.environ.get('HFC_FAULT_REPORT') or 'fault' not in report.keywords:
        return
    if report.when == 'call' or report.outcome != 'passed':
        outcome = 'xfailed' if hasattr(report, 'wasxfail') else report.outcome
        if _OUTCOMES.get(report.nodeid) in (None, 'passed'):
            _OUTCOMES[report.nodeid] = outcome


def pytest_sessionfinish(session):
    """Write the fault outcomes where ``make faults`` asked for them."""
    import json
    import os
    path = os.environ.get('HFC_FAULT_REPORT')
    if path:
        with open(path, 'w') as f:
            json.dump(_OUTCOMES, f, indent=1, sort_keys=True)
