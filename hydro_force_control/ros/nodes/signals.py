"""
Stop signals of the node processes: SIGINT or SIGTERM at any moment ends a node with exit 0.

Left to Python and rclpy, a node's life has three holes: a SIGINT during the imports (the first
~0.2 s) raises KeyboardInterrupt inside some import (a traceback, exit 130); a SIGTERM before
``rclpy.init`` kills the process (exit 143); and a SIGINT inherited as ignored (a shell's
background job) stays ignored until rclpy installs its handler, so an early one is lost and the
node runs on. Then rclpy's own handler raises KeyboardInterrupt wherever the main thread is,
including inside ``destroy_node``.

:func:`install` sets a handler for both signals explicitly (over an inherited ``SIG_IGN``) and
unblocks them (a signal that arrived while an inherited mask blocked them is delivered then). It
runs before the heavy imports: from :mod:`hydro_force_control.ros.nodes` itself when the process
is ``python -m`` one of the node modules, and first thing in the console-script entry points
(:mod:`~hydro_force_control.ros.nodes.entry`). Until :func:`hold` the handler exits at once with
0 (nothing is set up yet: no DDS participant, no publisher); :func:`~.process.run` calls
:func:`hold` before ``rclpy.init``, and from then on the handler only records the request, which
the spin loop polls to tear the node down in order (no exception inside a callback or
``destroy_node``); once the node is down, :func:`ignore` keeps a late signal from killing the
exiting interpreter. rclpy's own signal handlers are not installed.

A signal that arrives before the interpreter runs any code (its first ~40 ms: start-up and
``site``) gets the kernel's default action; no code in the process can change that.

Standard library only: this module is imported before anything else of a node.
"""

import os
import signal
import sys

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

# The modules run with ``python -m`` as node processes (nodegraph.NODES has the same; a test
# checks that they agree).
NODE_MODULES = (
    'hydro_force_control.ros.nodes.controller_node',
    'hydro_force_control.ros.nodes.plant_node',
    'hydro_force_control.ros.nodes.deadtime_relay_node',
)

_state = {'requested': None, 'hold': False}


def install():
    """Handle SIGINT and SIGTERM from now on (also over an inherited SIG_IGN); unblock them."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _on_signal)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def hold():
    """Record stop signals from now on instead of exiting at once (see :func:`requested`)."""
    _state['hold'] = True


def ignore():
    """
    Ignore both signals from now on: the node has stopped and the interpreter is exiting.

    Python resets the handlers it installed to the default action when it finalizes, so a late
    SIGTERM (a launcher's follow-up to its SIGINT) would kill the exiting process (143) and hide
    its exit code; an ignore survives finalization.
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def requested():
    """Return the first stop signal received (a ``signal.Signals``), or None."""
    return _state['requested']


def _on_signal(signum, frame):
    if _state['requested'] is None:
        _state['requested'] = signal.Signals(signum)
    if not _state['hold']:
        _exit_now()


def _exit_now():
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:   # e.g. a reentrant flush: the signal came in the middle of a write
            pass
    os._exit(0)


def launched_as_node():
    """
    Return True while Python locates the ``-m`` module of this process and it is a node module.

    During that search ``sys.argv[0]`` is ``'-m'``; ``sys.orig_argv`` holds the module name.
    """
    if sys.argv[:1] != ['-m']:
        return False
    argv = sys.orig_argv
    for i, arg in enumerate(argv[1:-1], start=1):
        if arg == '-m':
            return argv[i + 1] in NODE_MODULES
    return False
