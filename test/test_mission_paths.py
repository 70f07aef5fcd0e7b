"""The one rule for guidance's answers to a mission's path (missions/paths.py), which the
lock-step monitor and the real-time and HIL runs share: only a rejection of the mission's own
path, before the run started, fails the run; a path somebody else sent is a note."""

from robosalmon_msgs.msg import GuidanceStatus
from robosalmon_ros.interface.messages import path_answer
from robosalmon_ros.missions.paths import PATH_STAMP_NS, PathAnswers, is_path_answer

QUEUED, REJECTED = int(GuidanceStatus.STATE_QUEUED), int(GuidanceStatus.STATE_REJECTED)
OTHER_STAMP_NS = 7_000_000_000


def test_a_rejection_of_the_missions_own_path_fails_the_run() -> None:
    answers = PathAnswers()
    assert answers.take(REJECTED, path_answer('legs too short', PATH_STAMP_NS)) is None
    assert answers.failure == ('guidance rejected the mission: '
                               + path_answer('legs too short', PATH_STAMP_NS))
    assert answers.notes == [] and not answers.queued


def test_a_rejection_of_another_path_is_a_note_and_the_run_goes_on() -> None:
    answers = PathAnswers()
    assert answers.take(QUEUED, path_answer('queued', PATH_STAMP_NS)) is None
    assert answers.queued
    note = answers.take(REJECTED, path_answer('NaN in a point', OTHER_STAMP_NS))
    assert note is not None and 'sent during the run' in note and 'NaN in a point' in note
    answers.started = True
    # the own stamp once the run is on: an answer to somebody's path of the same stamp
    assert answers.take(REJECTED, path_answer('frame odom', PATH_STAMP_NS)) is not None
    assert answers.failure is None and len(answers.notes) == 2


def test_another_path_queued_is_no_answer_to_the_missions_own() -> None:
    answers = PathAnswers()
    answers.take(QUEUED, path_answer('queued', OTHER_STAMP_NS))
    assert not answers.queued
    assert is_path_answer(QUEUED) and is_path_answer(REJECTED)
    assert not is_path_answer(int(GuidanceStatus.STATE_ACTIVE))
