"""What became of a request, typed, so callers never read the event log to find out."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Answer(Enum):
    """A request's state. ``request()`` answers QUEUED or REFUSED at once; a queued request is
    later ACCEPTED (a plan was adopted, or the layer already plays a target), REFUSED (no path
    in time) or WITHDRAWN (a later request replaced it, or a release or rule 2 dropped it)."""

    QUEUED = "queued"
    ACCEPTED = "accepted"
    REFUSED = "refused"
    WITHDRAWN = "withdrawn"


@dataclass
class RequestOutcome:
    """The answer to one request or release; the controller updates a queued one in place."""

    answer: Answer
    reason: str = ""

    @classmethod
    def refuse(cls, reason: str) -> RequestOutcome:
        return cls(Answer.REFUSED, reason)

    @property
    def accepted(self) -> bool:
        """Taken in: queued, or already accepted (not refused, not withdrawn)."""
        return self.answer in (Answer.QUEUED, Answer.ACCEPTED)

    @property
    def refused(self) -> bool:
        return self.answer is Answer.REFUSED

    @property
    def settled(self) -> bool:
        """No longer queued: the answer is final."""
        return self.answer is not Answer.QUEUED
