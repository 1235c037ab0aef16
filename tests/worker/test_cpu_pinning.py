"""A rig worker's threads pinned to one CPU (their frame hand-offs are cheap there)."""

from __future__ import annotations

import os
import threading

import pytest

from valverig.worker.process import WorkerConfigError, pin_to_cpu


def _in_thread(fn):
    """Run ``fn`` in a fresh thread (pinning is per thread: the test process stays free)."""
    out: dict = {}

    def run() -> None:
        try:
            out["value"] = fn()
        except Exception as err:
            out["error"] = err

    t = threading.Thread(target=run)
    t.start()
    t.join()
    if "error" in out:
        raise out["error"]
    return out["value"]


def test_auto_pins_this_thread_and_the_threads_it_starts_to_one_allowed_cpu():
    allowed = os.sched_getaffinity(0)

    def pin_and_start():
        cpu = pin_to_cpu("auto", "sim-1")
        seen: list[set[int]] = []
        child = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
        child.start()
        child.join()
        return cpu, os.sched_getaffinity(0), seen[0]

    cpu, mine, childs = _in_thread(pin_and_start)
    if len(allowed) < 2:
        assert cpu is None and mine == allowed  # nothing to choose from
    else:
        assert cpu in allowed and mine == {cpu} and childs == {cpu}
        assert _in_thread(lambda: pin_to_cpu("auto", "sim-1")) == cpu  # stable per rig
    assert os.sched_getaffinity(0) == allowed  # the calling test thread is untouched


def test_none_leaves_the_affinity_and_a_cpu_number_pins_to_it():
    allowed = sorted(os.sched_getaffinity(0))
    assert _in_thread(lambda: (pin_to_cpu("none", "x"), os.sched_getaffinity(0))) == (
        None, set(allowed))
    last = allowed[-1]
    assert _in_thread(lambda: (pin_to_cpu(str(last), "x"), os.sched_getaffinity(0))) == (
        last, {last})


@pytest.mark.parametrize("bad, why", [("9999", "may run on CPUs"), ("fast", "auto, none or")])
def test_a_bad_cpu_is_refused_with_the_reason(bad, why):
    with pytest.raises(WorkerConfigError, match=why):
        _in_thread(lambda: pin_to_cpu(bad, "x"))
