"""
Record, play, replay, plot and export rosbag2 bags of the package's topics (no rosbag2 needed).

Bags are rosbag2 directories (storage mcap, metadata version 9) that ``ros2 bag`` on a Jazzy
install reads and plays; ``record`` and ``play`` are rclpy nodes, everything else is offline
(:mod:`hydro_force_control.bag`). Usable as ``ros2 run hydro_force_control bag ...``.

Examples::

    bag record -o run1 --duration 10          # the package's topics
    bag play run1 --clock 1000 --rate 1.0
    bag replay run1 --params faster.yaml --out replay1
    bag plot run1 --out run1.png
    bag export run1 --csv run1.csv
    bag reindex run1                          # a killed recorder's bag
"""


import argparse
import errno
import json
import signal
import sys

from hydro_force_control.bag import BagError, CommandError

#: What the bag tools need beyond ROS itself (Jazzy has no rosdep keys for them).
INSTALL_HINT = 'pip install rosbags==0.11.9 mcap==1.6.0'

# --------------------------------------------------------------------------- command line


def _parser():
    p = argparse.ArgumentParser(prog='bag', description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='command', required=True)
    r = sub.add_parser('record', help='record topics into a new bag (mcap, metadata v9)')
    r.add_argument('-o', '--output', required=True, help='bag directory (new or empty)')
    g = r.add_mutually_exclusive_group()
    g.add_argument('--topics', nargs='+', help="topics to record (default: the package's)")
    g.add_argument('-a', '--all', action='store_true', help='record every visible topic')
    r.add_argument('--duration', type=float, help='stop after this many seconds (wall)')
    r.add_argument('--use-sim-time', action='store_true', help='timestamps from /clock')
    r.add_argument('--params-node', default='/controller',
                   help="node whose parameters are stored with the bag ('' for none)")
    pl = sub.add_parser('play', help='publish a bag with its recorded timing and QoS')
    pl.add_argument('bag')
    pl.add_argument('-r', '--rate', type=float, default=1.0)
    pl.add_argument('--clock', type=float, nargs='?', const=1000.0, default=None,
                    metavar='HZ', help='publish /clock (default 1000 Hz when given)')
    pl.add_argument('-l', '--loop', action='store_true')
    pl.add_argument('--topics', nargs='+')
    pl.add_argument('--remap', nargs='+', metavar='FROM:=TO')
    pl.add_argument('-d', '--delay', type=float, default=0.0,
                    help='wait this long (s) after creating the publishers')
    pl.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                    help='first wait up to S s until every publisher has a subscriber')
    rp = sub.add_parser('replay', help='offline: recompute the commands with other parameters')
    rp.add_argument('bag')
    rp.add_argument('--params', nargs='+', default=[], metavar='YAML',
                    help='controller params files applied over the recorded parameters')
    rp.add_argument('-p', '--set', nargs='+', default=[], metavar='NAME:=VALUE')
    rp.add_argument('--mode', choices=('auto', 'state', 'sensors'), default='auto',
                    help='inputs from the recorded ~/state (exact) or the sensor topics')
    rp.add_argument('--out', required=True, help='output directory (new or empty)')
    pt = sub.add_parser('plot', help='force, target, command, position and stabilizer plots')
    pt.add_argument('bag')
    pt.add_argument('--out', required=True, help='PNG file')
    ex = sub.add_parser('export', help='the per-cycle trace as CSV')
    ex.add_argument('bag')
    ex.add_argument('--csv', required=True)
    ri = sub.add_parser('reindex', help="rebuild a killed recorder's bag (mcap + metadata)")
    ri.add_argument('bag')
    info = sub.add_parser('info', help='topics, types and counts of a bag')
    info.add_argument('bag')
    return p


def main(argv=None):
    """Run the ``bag`` command; return an exit code (2 on bad input, with one line)."""
    argv = sys.argv[1:] if argv is None else argv
    # ros2 run passes --ros-args ...; they are for rclpy, not for argparse.
    ros_args = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    args = _parser().parse_args(argv)
    rcl_args = [sys.argv[0]] + ros_args
    # SIGTERM ends a recording like SIGINT does (writer closed, metadata written).
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        # Imported here so that a missing dependency is one line, not a traceback.
        from hydro_force_control.bag import storage
        from hydro_force_control.bag.commands import (export_command, plot_command,
                                                      replay_command)
        from hydro_force_control.bag.rosio import play, record
        if args.command == 'reindex':
            import mcap  # noqa: F401 (reindex reads the mcap records itself)
    except ImportError as e:
        print(f'bag {args.command}: error: {e.name or e} is not installed; the bag tools need '
              f'rosbags and mcap ({INSTALL_HINT})', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0    # stopped before it began: nothing written, nothing to clean up
    try:
        if args.command == 'record':
            counts = record(args.output, args.topics, args.all, args.duration,
                            args.use_sim_time, args.params_node, rcl_args)
            print(json.dumps({'bag': args.output, 'messages': counts}, indent=2))
        elif args.command == 'play':
            counts = play(args.bag, args.rate, args.clock, args.loop, args.topics, args.remap,
                          args.delay, rcl_args, args.wait_for_subscribers)
            print(json.dumps({'bag': args.bag, 'published': counts}, indent=2))
        elif args.command == 'replay':
            metrics = replay_command(args.bag, args.out, args.params, args.set, args.mode)
            print(json.dumps(metrics, indent=2, sort_keys=True))
        elif args.command == 'plot':
            n = plot_command(args.bag, args.out)
            print(f'{args.out}: {n} cycles')
        elif args.command == 'export':
            n = export_command(args.bag, args.csv)
            print(f'{args.csv}: {n} cycles')
        elif args.command == 'reindex':
            counts = storage.reindex(args.bag)
            print(json.dumps({'bag': args.bag, 'messages': counts}, indent=2))
        elif args.command == 'info':
            info = storage.bag_info(args.bag)
            print(json.dumps({'bag': args.bag, 'message_count': info['message_count'],
                              'topics': {t: {'type': m, 'count': c}
                                         for t, (m, c) in info['topics'].items()}}, indent=2))
    except KeyboardInterrupt:
        return 0
    except (BagError, CommandError) as e:
        print(f'bag {args.command}: error: {e}', file=sys.stderr)
        return 2
    except OSError as e:
        if args.command == 'record' and e.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
            # A full disk: what the recorder flushed (once per second) is still on disk.
            print(f'bag record: error: cannot write the bag ({e.strerror}); the messages '
                  f'flushed before it are kept: run `bag reindex {args.output}`',
                  file=sys.stderr)
            return 2
        print(f'bag {args.command}: error: {e.strerror or e}: {e.filename or ""}'.rstrip(': '),
              file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
