"""Several fish in one world (a mission file's ``vehicles:``) on the node graph.

Each vehicle runs the five nodes of the simulated graph in its namespace, with its own merged
scenario's parameters (one params file, keyed by namespace); every plant runs with
``time_master: world`` and one ``world_clock`` grants the ticks, so there is one ``/clock`` and
every vehicle's tick k runs before any vehicle's tick k + 1. The current is the world's: each
vehicle's current node computes the same field (one seed, counter-based noise, uniform in space)
for its own plant's tick. One recorder writes one bag for the world; one monitor per vehicle
collects its rows, and each vehicle's run ends where it would end alone (its mission completed,
or the time-out); the world stops when every vehicle's run has ended, or one failed.
"""

import argparse
import gc
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from std_srvs.srv import Trigger

from robosalmon_ros.commands.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    OutputError,
    Progress,
    default_run_dir,
    model_file_arg,
    out_dir_problem,
    print_summary,
    world_outputs,
    write_world_outputs,
)
from robosalmon_ros.commands.mission import (
    WORLD_CLOCK_STATUS,
    MissionMonitor,
    ProgressCallback,
    collected_run,
    live_view_port,
    no_run_exit,
    phase_times,
)
from robosalmon_ros.core.runner import RunResult
from robosalmon_ros.core.scenario import World
from robosalmon_ros.interface.graph import (
    LIVE_VIEW,
    NODES,
    WORLD_CLOCK,
    live_view_args,
    write_world_params_file,
)
from robosalmon_ros.runtime.node import SpinSlices, make_executor, spin_slices_until
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import RECORDER, Supervisor, use_ros_environment


@dataclass
class WorldOutcome:
    """How a run of several fish ended: each vehicle's result and failure (None: its run
    reached its end), the node exit codes, notes and phase wall times."""

    results: list[RunResult]
    failures: list[str | None]
    failure: str | None
    exit_codes: dict[str, int | None]
    notes: list[str]
    timing_s: dict[str, float]


class VehicleProgress:
    """The world's progress: the time of the vehicles still running (in lock-step they share
    it; one whose run has ended stops reporting), and the waypoints reached by all."""

    def __init__(self, progress: ProgressCallback | None, count: int) -> None:
        self.progress = progress
        self.times = [0.0] * count
        self.waypoints = [(0, 0)] * count  # (active index, waypoints) of each vehicle

    def of(self, index: int) -> ProgressCallback | None:
        if self.progress is None:
            return None

        def report(t_s: float, duration_s: float, active: int, n_waypoints: int) -> None:
            self.times[index] = t_s
            self.waypoints[index] = (min(active, n_waypoints), n_waypoints)
            if self.progress is not None:
                self.progress(max(self.times), duration_s,
                              sum(a for a, _ in self.waypoints),
                              sum(n for _, n in self.waypoints))
        return report


def run_world_mission(
    world: World, out_dir: Path, domain_id: int | None = None,
    progress: ProgressCallback | None = None, startup_timeout_s: float = 60.0,
    silence_timeout_s: float = 20.0, stop: StopFlag | None = None,
    live_view_port: int | None = None,
) -> WorldOutcome:
    """Run every vehicle of ``world`` on the node graph in lock-step under one world clock;
    ``stop`` (a signal) ends the run after the ticks collected so far."""
    stop = stop or StopFlag()
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / 'node_params.yaml'
    write_world_params_file(params_file, world)
    env = use_ros_environment(domain_id, out_dir / 'log')
    children = Supervisor(out_dir, env)
    context = rclpy.Context()
    rclpy.init(args=['robosalmon_mission'], context=context)
    executor = make_executor(context)
    monitors: list[MissionMonitor] = []
    marks = {'begin': time.monotonic()}
    first = world.first
    ticker = VehicleProgress(progress, len(world.vehicles))
    try:
        slices: SpinSlices | None = None
        for i, sc in enumerate(world.vehicles):
            monitor = MissionMonitor(sc, ticker.of(i), silence_timeout_s, context,
                                     in_namespace=True, slices=slices,
                                     startup_timeout_s=startup_timeout_s)
            slices = monitor.slices
            monitors.append(monitor)
            executor.add_node(monitor)
            monitor.subscribe_streams()
        assert slices is not None  # (a world has a vehicle)
        shared = slices
        stop.on_stop = lambda: executor.create_task(shared.end_slice)
        for name, sc in zip(world.names, world.vehicles, strict=True):
            args = ['--ros-args', '--params-file', str(params_file), '-r',
                    f'__ns:={sc.namespace}']
            for node in NODES:
                children.start(f'{name}/{node}', args=args, node=node)
        children.start(WORLD_CLOCK, args=['--ros-args', '--params-file', str(params_file)])
        if first.record:
            children.start(RECORDER, args=['--ros-args', '-p', f'output:={out_dir / "bag"}',
                                           '-p', 'use_sim_time:=true'])
        if live_view_port is not None:
            namespaces = ','.join(sc.namespace for sc in world.vehicles)
            children.start(LIVE_VIEW, args=[
                '--ros-args', '-p', f'namespaces:=[{namespaces}]',
                *live_view_args(first, live_view_port, True)])
        for monitor in monitors:
            monitor.child_check = children.problem
            monitor.publish_waypoints()
        gc.freeze()  # as in spin_nodes

        def ended() -> bool:
            return all(m.out.done for m in monitors) or any(m.out.failure for m in monitors)

        ready = spin_slices_until(
            executor, shared, lambda: stop.stop or ended() or all(
                m.start_client.service_is_ready() and m.queued and m.graph_ready()
                for m in monitors), startup_timeout_s)
        if stop.stop or ended():
            pass  # stopped (or failed) before tick 0: no start
        elif not ready:
            waiting = '; '.join(f'{sc.namespace}: {m.not_ready()}' for sc, m in zip(
                world.vehicles, monitors, strict=True) if not (
                    m.start_client.service_is_ready() and m.queued and m.graph_ready()))
            monitors[0].out.failure = (f'the graph did not come up within '
                                       f'{startup_timeout_s:.0f} s; waiting for: {waiting}')
        else:
            marks['start'] = time.monotonic()
            futures = [m.start_client.call_async(Trigger.Request()) for m in monitors]
            for monitor in monitors:
                monitor.started = True
                monitor.last_row_wall = time.monotonic()
            spin_slices_until(executor, shared, lambda: stop.stop or ended() or all(
                f.done() for f in futures), 30.0)
            spin_slices_until(executor, shared, lambda: stop.stop or ended(), 1e9)
    finally:
        stop.on_stop = None
        marks['end'] = time.monotonic()
        codes = children.stop()
        executor.shutdown()
        for monitor in monitors:
            monitor.destroy_node()
        rclpy.try_shutdown(context=context)
    marks['stopped'] = time.monotonic()
    results: list[RunResult] = []
    failures: list[str | None] = []
    notes: list[str] = []
    for sc, monitor in zip(world.vehicles, monitors, strict=True):
        result, failure, vehicle_notes = collected_run(sc, monitor, stop)
        results.append(result)
        failures.append(failure)
        notes += [f'{sc.namespace}: {note}' for note in vehicle_notes]
    marks['collected'] = time.monotonic()
    named: list[str] = []
    for sc, failure in zip(world.vehicles, failures, strict=True):
        # the world clock's ERROR reaches every vehicle's monitor: it is said once
        text = failure if not failure or failure.startswith(WORLD_CLOCK_STATUS) else (
            f'{sc.namespace}: {failure}')
        if text and text not in named:
            named.append(text)
    failure = '; '.join(named) or children.unclean(codes)
    return WorldOutcome(results=results, failures=failures, failure=failure or None,
                        exit_codes=codes, notes=[*notes, *children.notes()],
                        timing_s=phase_times(marks))


def cmd_world_mission(args: argparse.Namespace, path: Path, stop: StopFlag) -> int:
    """``robosalmon mission FILE`` for a file with ``vehicles:``: exit 0 when every vehicle
    completes its mission (or, without waypoints, reaches the end); 1 names each vehicle that
    timed out, stalled or failed; 2 bad input; 130/143 on a signal."""
    from robosalmon_ros.core.errors import RoboSalmonError
    from robosalmon_ros.interface.config import load_world

    try:
        world = load_world(path, model_file_arg(args.model))
    except RoboSalmonError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.single_process or args.hil or args.realtime:
        print('robosalmon mission: several vehicles run as separate processes in lock-step '
              '(not with --single-process, --hil or --realtime)', file=sys.stderr)
        return EXIT_BAD_INPUT
    live_port = live_view_port(args)  # (free: mission_args_problem checked it)
    out = Path(args.out) if args.out else default_run_dir('mission')
    problem = out_dir_problem(out, overwrite=args.overwrite, outputs=world_outputs(world.names))
    if problem:
        print(f'robosalmon mission: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = Progress(f'{path.stem} ({len(world.vehicles)} fish)')
    wall = time.monotonic()
    try:
        outcome = run_world_mission(world, out, domain_id=args.domain_id, progress=progress,
                                    stop=stop, live_view_port=live_port)
    except OSError as exc:
        progress.close()
        print(f'robosalmon mission: cannot write to {exc.filename or out}: '
              f'{exc.strerror or exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    progress.close()
    wall = time.monotonic() - wall
    if all(len(r.log) == 0 for r in outcome.results):
        return no_run_exit(stop, outcome.failure)
    try:
        summaries = write_world_outputs(
            outcome.results, world.names, out, f'{path.stem} (ROS graph)',
            {'scenario_file': str(path), 'model_file': args.model, 'wall_time_s': wall,
             'graph': 'world', 'live_view_port': live_port, 'failure': outcome.failure,
             'node_exit_codes': outcome.exit_codes, 'notes': outcome.notes,
             'interrupted_by': stop.signal_name or None,
             'phase_wall_time_s': {k: round(v, 3) for k, v in outcome.timing_s.items()}},
            args.command_line, ends=outcome.failures, plot=not args.no_plot)
    except OutputError as exc:
        print(f'robosalmon mission: {exc}', file=sys.stderr)
        return stop.exit_code or EXIT_FAILED
    for name, summary in zip(world.names, summaries, strict=True):
        print_summary(f'{path.stem}/{name}', summary, wall, out / name)
    for note in outcome.notes:
        print(f'robosalmon mission: note: {note}', file=sys.stderr)
    interrupted = any(r.end_reason == 'interrupted' for r in outcome.results)
    if stop.exit_code is not None and interrupted:
        return stop.exit_code
    if outcome.failure:
        print(f'robosalmon mission: FAILED: {outcome.failure}', file=sys.stderr)
        return EXIT_FAILED
    late = [sc.namespace for sc, r in zip(world.vehicles, outcome.results, strict=True)
            if sc.waypoints and not r.mission_completed]
    if late:
        print(f'robosalmon mission: timed out before the last waypoint: {", ".join(late)}',
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
