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

import functools
import gc
import re
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from rclpy.node import Node
from std_srvs.srv import Trigger

from robosalmon_ros.core.runner import ProgressCallback, RunResult
from robosalmon_ros.core.scenario import World
from robosalmon_ros.interface import topics
from robosalmon_ros.interface.graph import (
    LIVE_VIEW,
    SIM_NODES,
    WORLD_CLOCK,
    live_view_args,
    startup_budget_s,
    world_processes,
    write_world_params_file,
)
from robosalmon_ros.interface.parameters import string_override
from robosalmon_ros.missions.lockstep import (
    WORLD_CLOCK_STATUS,
    MissionMonitor,
    collected_run,
    compose_nodes,
    compose_recorder,
    recording_failure,
)
from robosalmon_ros.missions.outcome import WorldOutcome
from robosalmon_ros.missions.session import GraphSession
from robosalmon_ros.runtime.executors import SpinSlices, spin_slices_until
from robosalmon_ros.runtime.signals import StopFlag
from robosalmon_ros.runtime.supervisor import RECORDER, RECORDER_DRAIN_S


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


def vehicle_or_world(prefix: str) -> Callable[[str], bool]:
    """Whether a supervised child is one vehicle's (its name starts ``prefix``) or the
    world's (a name of no vehicle folder)."""
    return lambda child: child.startswith(prefix) or '/' not in child


def world_level(failure: str) -> bool:
    """Whether a monitor's failure is the world's own: its clock's ERROR, or the exit of a node
    of the world (the clock, the recorder, the live view) rather than of a vehicle."""
    # (a plant's ERROR that another node grants /world/tick is the world's too)
    return (failure.startswith(WORLD_CLOCK_STATUS) or topics.WORLD_TICK.name in failure
            or failure.partition(' ')[0] in (WORLD_CLOCK, RECORDER, LIVE_VIEW))


def names_namespace(text: str, namespace: str) -> bool:
    """Whether ``text`` names ``namespace`` (not merely a longer one: /fish1 in /fish10)."""
    return re.search(re.escape(namespace) + r'(?![A-Za-z0-9_/])', text) is not None


def run_world_mission(
    world: World, out_dir: Path, domain_id: int | None = None,
    progress: ProgressCallback | None = None, startup_timeout_s: float | None = None,
    silence_timeout_s: float = 20.0, stop: StopFlag | None = None,
    live_view_port: int | None = None, single_process: bool = False,
) -> WorldOutcome:
    """Run every vehicle of ``world`` on the node graph in lock-step under one world clock;
    ``stop`` (a signal) ends the run after the ticks collected so far. ``startup_timeout_s``:
    the wall time the graph gets to come up (None: what its number of processes needs).
    ``single_process``: every node (each fish's five, the clock, the recorder) composed in this
    process and its executor, the same lock-step over the same topics."""
    stop = stop or StopFlag()
    if startup_timeout_s is None:
        startup_timeout_s = startup_budget_s(
            1 if single_process else world_processes(len(world.vehicles)))
    out_dir.mkdir(parents=True, exist_ok=True)
    params_file = out_dir / 'node_params.yaml'
    write_world_params_file(params_file, world)
    monitors: list[MissionMonitor] = []
    first = world.first
    ticker = VehicleProgress(progress, len(world.vehicles))
    with GraphSession('robosalmon_mission', out_dir, domain_id, stop=stop,
                      preload=not single_process or live_view_port is not None) as session:
        children, executor = session.children, session.executor
        slices: SpinSlices | None = None
        for i, sc in enumerate(world.vehicles):
            monitor = session.add(MissionMonitor(
                sc, ticker.of(i), silence_timeout_s, session.context, in_namespace=True,
                slices=slices, startup_timeout_s=startup_timeout_s,
                over_dds=not single_process))
            slices = monitor.slices
            monitor.in_world = True
            monitors.append(monitor)
        assert slices is not None  # (a world has a vehicle)
        shared = slices
        stop.on_stop = lambda: executor.create_task(shared.end_slice)
        clock_args = ['--ros-args', '--params-file', str(params_file)]
        composed: list[Node] = []  # (the recorder, when this process records)
        for name, sc, monitor in zip(world.names, world.vehicles, monitors, strict=True):
            args = [*clock_args, '-r', f'__ns:={sc.namespace}']
            if single_process:
                monitor.tap_streams([session.add(node) for node in compose_nodes(
                    session.context, node_args=args)])
                continue
            for node in SIM_NODES:
                children.start(f'{name}/{node}', args=args, node=node)
        if single_process:
            from robosalmon_ros.nodes.world_clock import WorldClock

            session.add(WorldClock(context=session.context, cli_args=clock_args))
            if first.record:
                composed.append(session.add(compose_recorder(session.context, out_dir / 'bag')))
        else:
            children.start(WORLD_CLOCK, args=clock_args)
            if first.record:
                children.start(RECORDER, args=[
                    '--ros-args', *string_override('output', out_dir / 'bag'),
                    '-p', 'use_sim_time:=true'])
        if live_view_port is not None:
            namespaces = ','.join(sc.namespace for sc in world.vehicles)
            children.start(LIVE_VIEW, args=[
                '--ros-args', '-p', f'namespaces:=[{namespaces}]',
                *live_view_args(first, live_view_port, True)])
        for name, monitor in zip(world.names, monitors, strict=True):
            # a vehicle's own nodes and the world's (clock, recorder, live view): another
            # vehicle's exit is that vehicle's to report
            monitor.child_check = functools.partial(children.problem,
                                                    only=vehicle_or_world(f'{name}/'))
            monitor.publish_waypoints()
        gc.freeze()  # as in spin_nodes

        def ended() -> bool:
            return all(m.out.done for m in monitors) or any(m.out.failure for m in monitors)

        ready = spin_slices_until(
            executor, shared,
            lambda: stop.stop or ended() or all(m.ready_to_start() for m in monitors),
            startup_timeout_s)
        if stop.stop or ended():
            pass  # stopped (or failed) before tick 0: no start
        elif not ready:
            waiting = '; '.join(f'{sc.namespace}: {m.not_ready()}' for sc, m in zip(
                world.vehicles, monitors, strict=True) if not m.ready_to_start())
            monitors[0].out.failure = (f'the graph did not come up within '
                                       f'{startup_timeout_s:.0f} s; waiting for: {waiting}')
        else:
            session.mark('start')
            futures = [m.start_client.call_async(Trigger.Request()) for m in monitors]
            for monitor in monitors:
                monitor.started = True
                monitor.last_row_wall = time.monotonic()
            spin_slices_until(executor, shared, lambda: stop.stop or ended() or all(
                f.done() for f in futures), 30.0)
            spin_slices_until(executor, shared, lambda: stop.stop or ended(), 1e9)
            if single_process and first.record:
                # the recorder shares the executor: let it take what is queued for it
                spin_slices_until(executor, shared, lambda: False, RECORDER_DRAIN_S)
    results: list[RunResult] = []
    failures: list[str | None] = []
    notes: list[str] = []
    for sc, monitor in zip(world.vehicles, monitors, strict=True):
        result, failure, vehicle_notes = collected_run(sc, monitor, stop)
        results.append(result)
        failures.append(failure)
        notes += [f'{sc.namespace}: {note}' for note in vehicle_notes]
    # a fish the world stopped for another's failure did not fail, nor run out of time; a
    # failure of the world's own (its clock's ERROR, a world node's exit: it reaches every
    # monitor) is every fish's, and a fish's own only if it names it
    world_wide = next((f for f in failures if f and world_level(f)), None)
    own = [failure if failure and (not world_level(failure) or (
        failure.startswith(WORLD_CLOCK_STATUS) and names_namespace(failure, sc.namespace)))
           else None for sc, failure in zip(world.vehicles, failures, strict=True)]
    failed = [sc.namespace for sc, failure in zip(world.vehicles, own, strict=True) if failure]
    stopped_by: list[list[str]] = []
    for i, (sc, result) in enumerate(zip(world.vehicles, results, strict=True)):
        others = [ns for ns in failed if ns != sc.namespace]
        running = result.end_reason in ('duration', 'failed')  # not completed, not signalled
        if own[i] is None and others and running:
            results[i] = replace(result, end_reason='stopped')
            stopped_by.append(others)
            continue
        if own[i] is None and world_wide and running:
            results[i] = replace(result, end_reason='failed')
            failures[i] = failures[i] or world_wide
        stopped_by.append([])
    timing_s = session.phase_times()
    named: list[str] = []
    for sc, failure in zip(world.vehicles, failures, strict=True):
        # the world clock's ERROR reaches every vehicle's monitor: it is said once
        text = failure if not failure or failure.startswith(WORLD_CLOCK_STATUS) else (
            f'{sc.namespace}: {failure}')
        if text and text not in named:
            named.append(text)
    recording = recording_failure(composed)
    if recording and not named:
        named.append(recording)
    failure = '; '.join(named) or children.unclean(session.exit_codes)
    ends = [None if stoppers else f for f, stoppers in zip(failures, stopped_by, strict=True)]
    return WorldOutcome(results=results, failures=ends, failure=failure or None,
                        exit_codes=session.exit_codes, notes=[*notes, *children.notes()],
                        timing_s=timing_s, stopped_by=stopped_by)
