"""The ``robosalmon`` command's parser (architecture.md §6); each subcommand lives in
``robosalmon_ros/commands/``.

Exit codes (README "Exit codes"): 0 success (the run reached its end; record and replay also on
SIGINT/SIGTERM, which is how they end); 1 a run failed; 2 bad input (file, key or value, a
non-empty --out); 130 on SIGINT and 143 on SIGTERM for the commands that produce a run, after
writing what they have.
"""

import argparse
import importlib
import os
import re
import signal
import socket
import sys
from collections.abc import Callable, Sequence

OVERWRITE_HELP = ("replace an earlier run's outputs in --out (without it, a non-empty --out is "
                  'refused)')
MAX_PEERS = 64
MODEL_HELP = ("a model file (robosalmon fit's fit.yaml, or any YAML with a model: section): its "
              "model keys overlay the scenario's")


def command(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    """Subcommand ``name`` of ``robosalmon_ros/commands/<module>.py``, imported when it runs
    (so that ``robosalmon sim`` does not load rclpy)."""
    def run(args: argparse.Namespace) -> int:
        function = getattr(importlib.import_module(f'robosalmon_ros.commands.{module}'), name)
        return int(function(args))

    return run


def seconds(text: str) -> float:
    """A time-out or window from the command line: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number of seconds') from None
    if not (value > 0.0 and value < float('inf')):
        raise argparse.ArgumentTypeError(f'{text} s: must be finite and > 0')
    return value


def count(text: str) -> int:
    """A message count from the command line: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'{value}: must be >= 1')
    return value


def _integer_in(text: str, low: int, high: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f'{value} is outside {low}..{high}')
    return value


def domain_id(text: str) -> int:
    """A ROS domain id from the command line (0..232, what Fast DDS's ports allow)."""
    return _integer_in(text, 0, 232)


def tcp_port(text: str) -> int:
    return _integer_in(text, 1, 65535)


def peer_list(text: str) -> tuple[str, ...]:
    """--peers HOST,...: the hosts DDS reaches by unicast (ROS_STATIC_PEERS): each one host,
    not a broadcast, multicast or unspecified address."""
    from robosalmon_ros.runtime.dds import local_ipv4_networks, peer_address_problem

    hosts = tuple(h.strip() for h in text.split(',') if h.strip())
    if not hosts:
        raise argparse.ArgumentTypeError('name at least one host')
    if len(hosts) > MAX_PEERS:
        raise argparse.ArgumentTypeError(f'{len(hosts)} peers: at most {MAX_PEERS}')
    networks = local_ipv4_networks()
    for host in hosts:
        # IPv4 (the UDPv4 transport) by name or address; no port (Fast DDS tries the domain's)
        if not re.fullmatch(r'[A-Za-z0-9._-]{1,253}', host):
            raise argparse.ArgumentTypeError(f'{host!r} is not an IPv4 host name or address '
                                             '(no port, no IPv6)')
        try:
            found = socket.getaddrinfo(host, None, socket.AF_INET)
        except (OSError, UnicodeError) as exc:  # what Fast DDS would fail on at start-up
            raise argparse.ArgumentTypeError(f'cannot resolve {host!r}: {exc}') from None
        for address in sorted({str(info[4][0]) for info in found}):
            problem = peer_address_problem(address, networks)
            if problem is not None:
                named = host if host == address else f'{host!r} ({address})'
                raise argparse.ArgumentTypeError(
                    f"{named} is {problem}: a peer is one host's unicast address")
    return hosts


def ros_options(parser: argparse.ArgumentParser, domain_help: str) -> None:
    """The options of a command that joins the graph: its ROS domain, and how far DDS looks
    for peers (README "Two hosts")."""
    parser.add_argument('--domain-id', type=domain_id, help=domain_help)
    parser.add_argument('--discovery', choices=('localhost', 'subnet'), default=None,
                        help='localhost (default): DDS held to 127.0.0.1; subnet: every '
                        'interface, UDP only (config/fastdds_network.xml), multicast discovery')
    parser.add_argument('--peers', type=peer_list, metavar='HOST,...',
                        help='hosts reached by unicast discovery (ROS_STATIC_PEERS), for '
                        'networks without multicast; implies leaving loopback')


def vehicle_namespace(text: str) -> str:
    """A vehicle's namespace from the command line (``fish1``, ``/fish1`` or ``/fish1/``),
    made absolute."""
    from robosalmon_ros.core.errors import ScenarioError
    from robosalmon_ros.interface.schema import absolute_namespace

    try:
        ns = absolute_namespace('--namespace', text[:-1] if text.endswith('/') and
                                len(text) > 1 else text)
    except ScenarioError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix('--namespace: ')) from None
    if ns == '/':
        raise argparse.ArgumentTypeError('an empty namespace names no vehicle')
    return ns


def plot_option(parser: argparse.ArgumentParser) -> None:
    """--no-plot of the commands that write a run (sim, mission)."""
    parser.add_argument('--no-plot', action='store_true',
                        help='write no plot.png (matplotlib is then not loaded: a quicker run)')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='robosalmon', description='RoboSalmon biomimetic AUV: simulation and tools.'
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    sim = sub.add_parser('sim', help='run a scenario on the pure core (no ROS)')
    sim.add_argument('file', help='scenario YAML (architecture.md §7 schema)')
    sim.add_argument('--out', help='output directory (default: runs/sim-<time>-<pid>)')
    sim.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    sim.add_argument('--model', metavar='FILE', help=MODEL_HELP)
    plot_option(sim)
    sim.set_defaults(func=command('sim', 'cmd_sim'))
    mission = sub.add_parser('mission', help='run a mission on the ROS 2 node graph')
    mission.add_argument('file', nargs='?', help='mission YAML (default: the square mission)')
    mission.add_argument('--out', help='output directory (default: runs/mission-<time>-<pid>)')
    mission.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    mission.add_argument('--model', metavar='FILE', help=MODEL_HELP)
    mission.add_argument('--single-process', action='store_true',
                         help='compose all nodes in one process and executor')
    plot_option(mission)
    ros_options(mission, 'ROS domain of this run')
    mission.add_argument('--hil', action='store_true',
                         help='hardware in the loop: the real servo through hardware_bridge '
                         '(real time)')
    mission.add_argument('--pololu-port', help="--hil: the Pololu board's serial port")
    mission.add_argument('--pic-port', help="--hil: the PIC's serial port")
    mission.add_argument('--calibration-file', help='--hil: servo_calibration.yaml')
    mission.add_argument('--foxglove', action='store_true',
                         help='start the live view with the graph: a Foxglove WebSocket server '
                         '(foxglove_bridge) on 127.0.0.1')
    mission.add_argument('--foxglove-port', type=tcp_port, default=None, metavar='N',
                         help='--foxglove: its port (default 8765)')
    mission.add_argument('--realtime', action='store_true',
                         help='run the graph on the wall clock (lock-step off): watch the '
                         'simulation at 1x')
    mission.add_argument('--remote-vehicle', action='store_true',
                         help="--hil: the shore's half; the board, controller and driver run on "
                         'the vehicle (robosalmon vehicle), over DDS')
    mission.set_defaults(func=command('mission', 'cmd_mission'))
    vehicle = sub.add_parser('vehicle', help="the vehicle computer's half: hardware_bridge, "
                             'heading_controller and tail_servo_driver in real time')
    vehicle.add_argument('file', nargs='?', help='a scenario: its controller and gait; with '
                         'heading_steps or an offset_schedule, the tank manoeuvre to run and '
                         'record')
    vehicle.add_argument('--pololu-port', required=True, help="the Pololu board's serial port")
    vehicle.add_argument('--pic-port', required=True, help="the PIC's serial port")
    vehicle.add_argument('--calibration-file', help='servo_calibration.yaml')
    vehicle.add_argument('--namespace', type=vehicle_namespace, metavar='NS',
                         help="the vehicle's namespace (default: the file's, /robosalmon)")
    vehicle.add_argument('--model', metavar='FILE', help=MODEL_HELP)
    vehicle.add_argument('--out', help='folder of its logs and bag (default: '
                         'runs/vehicle-<time>-<pid>)')
    vehicle.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    ros_options(vehicle, 'ROS domain (the same on both hosts)')
    vehicle.set_defaults(func=command('vehicle', 'cmd_vehicle'))
    record = sub.add_parser('record', help='record topics to an MCAP bag (mcap_recorder)')
    record.add_argument('--out', help='bag folder to create (default: runs/record-<time>/bag)')
    record.add_argument('--topics', nargs='+', metavar='TOPIC', help='topics (default: all)')
    record.add_argument('--use-sim-time', action='store_true',
                        help='log times from /clock (recording a simulation)')
    record.add_argument('--namespace', type=vehicle_namespace, metavar='NS',
                        help="one vehicle's topics (and /clock, /diagnostics); default: all")
    ros_options(record, 'ROS domain')
    record.set_defaults(func=command('bag_tools', 'cmd_record'))
    replay = sub.add_parser('replay', help='play a bag onto the graph (mcap_replayer)')
    replay.add_argument('bag', help='bag folder or .mcap file')
    replay.add_argument('--rate', type=float, default=1.0, help='rate factor (default 1)')
    replay.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds')
    replay.add_argument('--topics', nargs='+', metavar='TOPIC', help='topics (default: all)')
    replay.add_argument('--remap', nargs='+', metavar='OLD:=NEW', help='rename topics')
    replay.add_argument('--clock', action='store_true', help='publish /clock from the bag')
    replay.add_argument('--loop', action='store_true', help='play again and again')
    replay.add_argument('--wait', type=float, default=10.0, metavar='S',
                        help='longest wait for subscribers (default 10 s)')
    replay.add_argument('--namespace', type=vehicle_namespace, metavar='NS',
                        help="play one vehicle's topics (and /clock, /diagnostics)")
    ros_options(replay, 'ROS domain')
    replay.set_defaults(func=command('bag_tools', 'cmd_replay'))
    recover_p = sub.add_parser('recover', help='a finalized, indexed copy of a killed bag')
    recover_p.add_argument('bag', help='bag folder or .mcap file')
    recover_p.add_argument('--out', help='new bag folder (default: BAG_recovered)')
    recover_p.set_defaults(func=command('bag_tools', 'cmd_recover'))
    report = sub.add_parser('report', help='plots, summary, CSV and an HTML page from a bag')
    report.add_argument('bag', help='bag folder or .mcap file')
    report.add_argument('--out', help='output folder (default: BAG_report)')
    report.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    report.add_argument('--namespace', type=vehicle_namespace, metavar='NS',
                        help='the vehicle to report (needed when the bag holds several)')
    report.set_defaults(func=command('bag_tools', 'cmd_report'))
    check = sub.add_parser('replay-check',
                           help='replay regression: guidance and controller against a bag')
    check.add_argument('bag', help='a mission bag (DIR/bag)')
    check.add_argument('--params', help='node parameters (default: DIR/node_params.yaml)')
    check.add_argument('--rate', type=float, default=5.0, help='replay rate (default 5)')
    check.add_argument('--out', help='output folder (default: BAG_replay_check)')
    check.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    check.add_argument('--namespace', type=vehicle_namespace, metavar='NS',
                       help='the vehicle to check (needed when the bag holds several)')
    ros_options(check, 'ROS domain')
    check.set_defaults(func=command('bag_tools', 'cmd_replay_check'))
    fake = sub.add_parser('fake-board', help='the board emulator (Pololu + PIC on two PTYs)')
    fake.add_argument('--link-dir', help='also make DIR/pololu and DIR/pic symlinks')
    fake.add_argument('--telemetry-hz', type=float, default=100.0, help='POT_SAMPLE rate')
    fake.add_argument('--heading', action='store_true', help='send HEADING frames too')
    fake.add_argument('--yaw-deg', type=float, default=30.0, help='emulated heading, NED deg')
    fake.add_argument('--yaw-rate-deg-s', type=float, default=0.0, help='its turn rate')
    fake.set_defaults(func=command('board_tools', 'cmd_fake_board'))
    calib = sub.add_parser('calibrate-servo',
                           help='sweep the servo against the pot; write servo_calibration.yaml')
    calib.add_argument('--pololu-port', required=True)
    calib.add_argument('--pic-port', required=True)
    calib.add_argument('--pololu-baud', type=int, default=9600)
    calib.add_argument('--pic-baud', type=int, default=115200)
    calib.add_argument('--servo-channel', type=int, default=0)
    calib.add_argument('--from-us', type=float, default=900.0)
    calib.add_argument('--to-us', type=float, default=2100.0)
    calib.add_argument('--step-us', type=float, default=25.0)
    calib.add_argument('--dwell-s', type=float, default=0.2)
    calib.add_argument('--margin-us', type=float, default=50.0)
    calib.add_argument('--adc-per-rad', type=float,
                       help="the pot's counts per radian (default: the current calibration's)")
    calib.add_argument('--out', help='file to write (default: config/servo_calibration.yaml)')
    calib.set_defaults(func=command('board_tools', 'cmd_calibrate_servo'))
    param = sub.add_parser('param', help='set, get or list node parameters (ros2 param)')
    param_sub = param.add_subparsers(dest='param_command', required=True, metavar='ACTION')
    pset = param_sub.add_parser('set', help='set a parameter (also: param NODE NAME VALUE)')
    pset.add_argument('node', help='node name, e.g. /robosalmon/heading_controller')
    pset.add_argument('name', help='parameter name, e.g. controller')
    pset.add_argument('value', help='new value (YAML: smc, 0.5, 1, true, [-1.0, -2.0])')
    pget = param_sub.add_parser('get', help="a parameter's value")
    pget.add_argument('node', help='node name')
    pget.add_argument('name', help='parameter name')
    plist = param_sub.add_parser('list', help='every parameter of a node, with its value')
    plist.add_argument('node', help='node name')
    for action in (pset, pget, plist):
        action.add_argument('--timeout', type=seconds, default=10.0,
                            help='seconds to find the node')
        ros_options(action, 'ROS domain')
    pset.set_defaults(func=command('graph_tools', 'cmd_param'))
    pget.set_defaults(func=command('graph_tools', 'cmd_param_get'))
    plist.set_defaults(func=command('graph_tools', 'cmd_param_list'))
    start = sub.add_parser('start', help='start a waiting plant (calls sim/start)')
    start.add_argument('--namespace', default='/robosalmon', help='the graph (default '
                       '/robosalmon; relative names are made absolute)')
    start.add_argument('--timeout', type=seconds, default=10.0, help='seconds to find the plant')
    ros_options(start, 'ROS domain')
    start.set_defaults(func=command('graph_tools', 'cmd_start'))
    wps = sub.add_parser('waypoints', help='send a mission to los_guidance (latched)')
    wps.add_argument('file', nargs='?', help='a mission file (its waypoints:) or a YAML list '
                     'of {north_m, east_m}')
    wps.add_argument('--point', nargs='+', metavar='X,Y', default=[],
                     help='waypoints: north,east (--frame ned) or east,north (enu)')
    wps.add_argument('--frame', choices=('ned', 'enu'), default='ned')
    wps.add_argument('--namespace', default='/robosalmon', help='the graph (default /robosalmon)')
    wps.add_argument('--timeout', type=seconds, default=10.0,
                     help='seconds to wait for guidance (default 10)')
    ros_options(wps, 'ROS domain')
    wps.set_defaults(func=command('graph_tools', 'cmd_waypoints'))
    topic = sub.add_parser('topic', help='list, echo or measure the rate of topics')
    topic_sub = topic.add_subparsers(dest='topic_command', required=True, metavar='ACTION')
    tlist = topic_sub.add_parser('list', help='the topics on the graph, with their types')
    techo = topic_sub.add_parser('echo', help="print a topic's messages")
    techo.add_argument('topic', help='full topic name, e.g. /robosalmon/guidance/status')
    techo.add_argument('--once', action='store_true', help='print one message and exit')
    techo.add_argument('--count', type=count, help='exit after N messages (default: Ctrl-C)')
    techo.add_argument('--timeout', type=seconds,
                       help='exit 1 when the messages have not come within S seconds')
    thz = topic_sub.add_parser('hz', help="a topic's rate (wall clock), once a second")
    thz.add_argument('topic', help='full topic name')
    thz.add_argument('--window', type=seconds, default=5.0,
                     help='seconds averaged (default 5)')
    tlist.add_argument('--wait', type=seconds, default=2.0,
                       help='seconds of discovery before listing (default 2)')
    for action in (techo, thz):
        # a topic of a graph still starting (or across a network) can take seconds to show
        action.add_argument('--wait', type=seconds, default=10.0,
                            help='seconds of discovery before giving up (default 10)')
    for action in (tlist, techo, thz):
        ros_options(action, 'ROS domain')
    tlist.set_defaults(func=command('graph_tools', 'cmd_topic_list'))
    techo.set_defaults(func=command('graph_tools', 'cmd_topic_echo'))
    thz.set_defaults(func=command('graph_tools', 'cmd_topic_hz'))
    study = sub.add_parser('study', help='a grid x seeds study or a threshold search of '
                           'scenarios, in parallel (local workers or a Dask cluster)')
    study.add_argument('file', help='study YAML (README, "Studies")')
    study.add_argument('--out', help='output directory (default: runs/study-<name>-<time>)')
    study.add_argument('--workers', type=count,
                       help='local worker processes (default: one per core; 1: in process)')
    study.add_argument('--scheduler', metavar='ADDRESS',
                       help='run the cases on a Dask scheduler, e.g. tcp://127.0.0.1:8786')
    study.add_argument('--scheduler-wait', type=seconds, metavar='S',
                       help='how long the scheduler may have no worker before the study gives '
                            'up, exit 1 (default 120)')
    again = study.add_mutually_exclusive_group()
    again.add_argument('--resume', action='store_true',
                       help='go on with the study in --out: skip the cases in its results.csv')
    again.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    study.add_argument('--no-progress', action='store_true', help='no progress bar')
    study.set_defaults(func=command('study', 'cmd_study'))
    fit = sub.add_parser('fit', help='fit model parameters to recorded runs (bags)')
    fit.add_argument('bags', nargs='+', metavar='BAG', help='bags of this project (folders or '
                     '.mcap files): vehicle, HIL or simulator')
    fit.add_argument('--params', default='eta_t,k_d,tendon_bias_deg', metavar='KEYS',
                     help="comma-separated keys of the scenario's model: section, or the "
                     'servo gains servo.kp, servo.kd, servo.ki (default: '
                     'eta_t,k_d,tendon_bias_deg)')
    fit.add_argument('--segments', default='auto', metavar='auto|FILE',
                     help='auto (straight swims, turns, heading steps found in the signals) or '
                     'a YAML list of {bag, t_start_s, t_end_s, kind} windows')
    fit.add_argument('--namespace', metavar='NS', help="the vehicle's namespace in the bags "
                     '(default: the one they hold)')
    fit.add_argument('--model', metavar='FILE', help='start from a model file (an earlier '
                     'fit.yaml): its model: and servo: keys over the defaults')
    fit.add_argument('--out', metavar='DIR',
                     help='output directory (default: runs/fit-<time>-<pid>)')
    fit.add_argument('--overwrite', action='store_true', help=OVERWRITE_HELP)
    fit.add_argument('--no-plot', action='store_true',
                     help='report.html with its tables and no plots (matplotlib is then not '
                     'loaded: a quicker fit)')
    fit.set_defaults(func=command('fit', 'cmd_fit'))
    ident = sub.add_parser(
        'identify', help='identify Nomoto K, T and the sway-yaw model; design the default gains'
    )
    ident.add_argument(
        '--write', nargs='?', const='-', metavar='FILE',
        help='write the identified model (default: config/identified_model.yaml); with '
        '--model, FILE is needed and gets the model and the gains designed on it',
    )
    ident.add_argument('--model', metavar='FILE', help="identify on a model file's model keys "
                       "(robosalmon fit's fit.yaml) over the defaults")
    ident.set_defaults(func=command('identify', 'cmd_identify'))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robosalmon`` console script."""
    parser = build_parser()
    words = list(sys.argv[1:] if argv is None else argv)
    # `robosalmon param NODE NAME VALUE` (the first form) is `param set`
    if len(words) >= 2 and words[0] == 'param' and words[1] not in (
            'set', 'get', 'list', '-h', '--help'):
        words.insert(1, 'set')
    args = parser.parse_args(words)
    args.command_line = ['robosalmon', *words]
    if getattr(args, 'discovery', None) or getattr(args, 'peers', None):
        from robosalmon_ros.runtime.supervisor import use_discovery

        # this process's environment: the command's own node and every node it starts
        use_discovery(os.environ, args.discovery or 'localhost', args.peers or ())
    rmw = os.environ.get('RMW_IMPLEMENTATION', '')
    if rmw not in ('', 'rmw_fastrtps_cpp') and hasattr(args, 'discovery'):
        print(f'robosalmon: RMW_IMPLEMENTATION={rmw}: these ROS 2 wheels carry rmw_fastrtps_cpp '
              'only (unset it, or set rmw_fastrtps_cpp)', file=sys.stderr)
        return 2
    if hasattr(args, 'discovery'):
        from robosalmon_ros.runtime.dds import type_propagation_problem

        problem = type_propagation_problem(os.environ)
        if problem:
            print(f'robosalmon: WARN: {problem}', file=sys.stderr)
    # a command installs its own stop handlers (runtime/signals.py); a caller in this process
    # (a test, a notebook) gets its own back
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # a reader that went away is met here, not in the exit's own flush
        return code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader of our output went away (`| head`): no traceback; stdout goes nowhere now,
        # so that the interpreter's own flush at exit does not fail again. (Before the clause
        # below, which would take it for any Exception: unbuffered output, PYTHONUNBUFFERED=1,
        # meets the closed pipe inside the command)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except Exception as exc:  # rclpy's RCLError (not imported here: sim loads no rclpy)
        if type(exc).__name__ != 'RCLError':
            raise
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f'robosalmon: ROS 2 refused: {first}', file=sys.stderr)
        return 1
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


if __name__ == '__main__':
    sys.exit(main())
