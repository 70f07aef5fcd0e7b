"""Every error class of the package is rooted at RoboSalmonError (issue 26), and rooting them
changed no exit code: each class, raised where its command meets it, still gives the code it
gave (the commands map a RoboSalmonError they catch to exit 2, so an order of handlers that took
a new subclass for it would show here). RecordError never leaves bag/reader.py (the damaged-bag
tests read past it); FitInterruptedError is test_fit's signalled fit (exit 130)."""

import importlib
import inspect
import pkgutil
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

import robosalmon_ros
from robosalmon_ros.cli import main
from robosalmon_ros.core.errors import RoboSalmonError

REPO = Path(__file__).resolve().parent.parent
# the classes that stood outside RoboSalmonError before issue 26
ONCE_OUTSIDE = {'StartupError', 'StudyError', 'FitInputError', 'OutputError', 'ToolError',
                'ParamClientError', 'RecordError', 'WorkerLostError', 'FitInterruptedError',
                'ParamValueError'}


def package_exceptions() -> Iterator[type[BaseException]]:
    """Every exception class a module of the package defines (every module imported)."""
    for info in pkgutil.walk_packages(robosalmon_ros.__path__, 'robosalmon_ros.'):
        module = importlib.import_module(info.name)
        for cls in vars(module).values():
            if (inspect.isclass(cls) and issubclass(cls, BaseException)
                    and cls.__module__ == module.__name__):
                yield cls


def test_every_error_class_of_the_package_is_a_robosalmon_error() -> None:
    classes = set(package_exceptions())
    assert {c.__name__ for c in classes} >= ONCE_OUTSIDE  # (the walk sees them all)
    outside = sorted(f'{c.__module__}.{c.__name__}' for c in classes
                     if c.__name__.endswith('Error') and not issubclass(c, RoboSalmonError))
    assert outside == []
    # what is not named an error is no error: requests to stop (a tool's, a spin's: rclpy's
    # ExternalShutdownException, which its executors pass on)
    others = sorted(c.__name__ for c in classes if not c.__name__.endswith('Error'))
    assert others == ['SliceOverrun', 'StopRequested']


def raises(error: BaseException) -> object:
    def raise_it(*_args: object, **_kwargs: object) -> object:
        raise error
    return raise_it


def short_scenario(tmp: Path) -> Path:
    path = tmp / 'short.yaml'
    path.write_text('duration_s: 0.2\n')
    return path


@pytest.mark.parametrize(('error', 'code'), [('ToolError', 1), ('ToolError-2', 2)])
def test_a_tool_error_keeps_its_own_exit_code(monkeypatch: pytest.MonkeyPatch, error: str,
                                              code: int) -> None:
    from robosalmon_ros.commands import graph_tools

    exc = graph_tools.ToolError('no graph', *(() if code == 1 else (code,)))
    monkeypatch.setattr(graph_tools, 'topic_list', raises(exc))
    assert main(['topic', 'list']) == code


@pytest.mark.parametrize(('name', 'code'), [('ParamValueError', 2), ('ParamClientError', 1)])
def test_a_parameter_client_error_keeps_its_exit_code(monkeypatch: pytest.MonkeyPatch,
                                                      name: str, code: int) -> None:
    from robosalmon_ros.runtime import param_client

    monkeypatch.setattr(param_client, 'set_remote_parameter',
                        raises(getattr(param_client, name)('refused')))
    assert main(['param', 'set', '/robosalmon/heading_controller', 'pid.kp', '1.0']) == code


def test_an_output_error_is_exit_1(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    from robosalmon_ros.commands import common, sim

    monkeypatch.setattr(sim, 'write_run_outputs', raises(common.OutputError('disk full')))
    assert main(['sim', str(short_scenario(tmp_path)), '--out', str(tmp_path / 'run'),
                 '--no-plot']) == 1
    assert 'robosalmon sim: disk full' in capsys.readouterr().err


@pytest.mark.parametrize(('name', 'code'), [('StudyError', 1), ('StudyInputError', 2)])
def test_a_study_error_keeps_its_exit_code(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                           name: str, code: int) -> None:
    """(WorkerLostError becomes a StudyError inside the study: test_study's lost scheduler is
    exit 1.)"""
    run = importlib.import_module('robosalmon_ros.study.run')  # (the package's run is its own)

    monkeypatch.setattr(run, 'run', raises(getattr(run, name)('no cluster')))
    study = REPO / 'config' / 'studies' / 'heading_steps.yaml'
    assert main(['study', str(study), '--out', str(tmp_path / 'study'), '--workers', '1',
                 '--no-progress']) == code


def test_a_fit_input_error_is_exit_2(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from robosalmon_ros.fit import recording

    monkeypatch.setattr(recording, 'load_recording',
                        raises(recording.FitInputError('no servo angle')))
    assert main(['fit', str(tmp_path), '--out', str(tmp_path / 'fit')]) == 2


def test_a_start_up_error_is_exit_2(monkeypatch: pytest.MonkeyPatch) -> None:
    from robosalmon_ros.runtime import lifecycle
    from robosalmon_ros.runtime.parameters import StartupError

    monkeypatch.setattr(lifecycle, 'hold_to_loopback', lambda _env: None)
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert lifecycle.run_node(raises(StartupError('rate out of range')),  # type: ignore[arg-type]
                                  args=['node']) == 2
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
