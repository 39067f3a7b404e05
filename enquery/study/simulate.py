"""Simulated participants, for trying a study design before people take it (and for tests).

A simulated participant holds one of the panel's preferences (a simulated teacher) and flips
its label with probability ``noise``; like anyone attending, it rejects a collision when the
other segment arrives cleanly (the obvious check's premise). ``random`` answers A or B by a
fair coin, ignoring everything: the participant the attention checks are there to catch.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from enquery.rollouts.trajectory import Trajectory
from enquery.study.app import StudyApp
from enquery.teachers.simulated import make_teacher


@dataclass(frozen=True)
class SimulatedParticipant:
    """A teacher's preference with label noise (``teacher`` "random": a coin)."""
    teacher: str
    noise: float = 0.0

    def answer(self, left: Trajectory, right: Trajectory, rng: np.random.Generator) -> str:
        """The button it presses for the pair shown (left = A)."""
        if self.teacher == "random":
            return "A" if rng.random() < 0.5 else "B"
        crash = (left.outcome == "collision", right.outcome == "collision")
        if crash[0] != crash[1]:
            return "B" if crash[0] else "A"
        pref = make_teacher(self.teacher)(left, right, rng)
        if pref is None:
            return "skip"
        if pref in (0.0, 1.0) and rng.random() < self.noise:
            pref = 1.0 - pref
        return {1.0: "A", 0.0: "B"}.get(float(pref), "equal")


def answer_all(app: StudyApp, participant: str, who: SimulatedParticipant,
               rng: np.random.Generator, response_ms: int = 2000) -> int:
    """Answer every unanswered item of ``participant`` through the app (the page's code path);
    returns how many were answered."""
    n = 0
    while True:
        shown = app.next_payload(participant)
        if shown["done"]:
            return n
        left, right = app.trajectories(app.study.plans[participant].items[shown["item"]])
        body = {"item": shown["item"], "answer": who.answer(left, right, rng),
                "response_ms": int(response_ms * rng.lognormal(0, 0.3))}
        app.record(participant, json.dumps(body).encode())
        n += 1
