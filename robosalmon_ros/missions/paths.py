"""The one rule for guidance's answers to a mission's path, for every kind of run.

A mission sends its own path stamped PATH_STAMP_NS; guidance answers each path it is sent,
naming it by its stamp (QUEUED, or REJECTED with the reason). A rejection of the mission's own
path before the run has started fails the mission: in lock-step until the plant's start, on
the wall clock until guidance reports its first tick. Any other rejection answers a path
somebody else sent during the run (a user's ``robosalmon waypoints``, a Foxglove client):
guidance keeps the active mission (README), and so does the run, with a note.
"""

from robosalmon_msgs.msg import GuidanceStatus
from robosalmon_ros.interface import messages as m

PATH_STAMP_NS = 0  # the mission's own path: stamped at sim time 0, as the run begins


class PathAnswers:
    """Guidance's answers to paths, seen by a mission: whether its own path is queued, the
    failure its rejection makes, and a note for each path of somebody else's refused.
    ``started``: set by the run once it has started (from then on no answer is its path's)."""

    def __init__(self, stamp_ns: int = PATH_STAMP_NS) -> None:
        self.stamp_ns = stamp_ns
        self.queued = False
        self.started = False
        self.failure: str | None = None
        self.notes: list[str] = []

    def take(self, state: int, message: str) -> str | None:
        """Take one guidance status; for a rejection of another path, the note made of it
        (the caller logs it), else None. A status that answers no path changes nothing."""
        own = m.answers_path(message, self.stamp_ns)
        if state == GuidanceStatus.STATE_QUEUED:
            self.queued = self.queued or own
        elif state == GuidanceStatus.STATE_REJECTED:
            if own and not self.started:
                self.failure = f'guidance rejected the mission: {message}'
            else:
                note = f'guidance rejected a path sent during the run: {message}'
                self.notes.append(note)
                return note
        return None


def is_path_answer(state: int) -> bool:
    """Whether a guidance status answers a path (QUEUED, REJECTED) rather than reports a tick."""
    return state in (GuidanceStatus.STATE_QUEUED, GuidanceStatus.STATE_REJECTED)
