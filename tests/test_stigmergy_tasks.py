"""Structured concurrency in the stigmergy algorithm: every task it starts (user nodes, ferries) has an
owner that awaits it, so when ``run()`` returns or raises (the runner cancelling it at the run's end, or
a node program failing) none of them is still pending."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import ClassVar

import pytest

import hail
from hail import registry
from hail_algorithms.stigmergy import Stigmergy
from hail_algorithms.stigmergy.nodes import UserNode

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "stigmergy.yaml"


class AuditedStigmergy(Stigmergy):
    """Keeps every task created, directly or not, by its own run(), and which were pending after it."""

    instances: ClassVar[list] = []

    def __init__(self, params):
        super().__init__(params)
        self.started: set[asyncio.Task] = set()
        self.pending_after: list[asyncio.Task] | None = None
        self.programs_seen = 0
        AuditedStigmergy.instances.append(self)

    async def run(self, ctx):
        loop = asyncio.get_running_loop()
        ours = {asyncio.current_task()}
        previous = loop.get_task_factory()

        def factory(loop, coro, **kwargs):
            task = asyncio.Task(coro, loop=loop, **kwargs)
            if asyncio.current_task() in ours:  # started by run() or by a task run() started
                ours.add(task)
                self.started.add(task)
            return task

        loop.set_task_factory(factory)
        try:
            await super().run(ctx)
        finally:
            loop.set_task_factory(previous)
            self.pending_after = [t for t in self.started if not t.done()]
            self.programs_seen = len(self.started)


def run_audited(overrides=None):
    registry.register(registry.ALGORITHMS, "test-audited-stigmergy", AuditedStigmergy)
    AuditedStigmergy.instances.clear()
    cfg = hail.load_config(EXAMPLE, {"defaults.driver": "mock", "algorithm.name": "test-audited-stigmergy",
                                     **(overrides or {})})
    result = hail.run(cfg)
    (algo,) = AuditedStigmergy.instances
    return result, algo


def test_no_task_of_the_algorithm_is_left_when_the_run_ends_at_its_duration():
    result, algo = run_audited({"run.duration_s": 300})
    assert result.stopped_by == "duration" and result.error is None
    assert algo.programs_seen >= 6  # four users and two ferries ran as tasks of their own
    assert algo.pending_after == []
    assert all(t.cancelled() for t in algo.started)  # each ended by the cancellation, none by an error


def test_a_failing_node_program_ends_the_others_before_run_raises(monkeypatch):
    real_visit = UserNode.visit
    visits = []

    def visit(self, t_s, ferry_id, marks):
        visits.append(t_s)
        if len(visits) == 5:
            raise RuntimeError("user node bug")
        return real_visit(self, t_s, ferry_id, marks)

    monkeypatch.setattr(UserNode, "visit", visit)
    result, algo = run_audited()
    assert result.stopped_by == "error"
    # The program's own error, not an exception group around it.
    assert result.error.startswith("RuntimeError: user node bug"), result.error
    assert result.run_time_s == pytest.approx(visits[-1])
    assert algo.pending_after == []
    failed = [t for t in algo.started if not t.cancelled() and t.exception() is not None]
    assert len(failed) == 1 and str(failed[0].exception()) == "user node bug"
