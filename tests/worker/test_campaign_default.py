"""The default campaign through the service reproduces what physics.md sec. 8.6 says the
model must reproduce: no unstable strategy-B sample (nor extreme) in the positioner-gain and
both compliance rows. The rows are the default ones (paper-nominal profile, the default
actuator, the nominal open+close stroke); sized for CI: 3 samples per row, strategy B."""

from __future__ import annotations

from helpers.campaigns import run_workers
from valverig.db import campaigns as svc
from valverig.db.session import make_engine, make_sessionmaker, transaction
from valverig.physics.campaign import MUST_REPRODUCE_KEYS, VERDICTS
from valverig.services import campaign_setup


def test_default_campaign_reproduces_the_must_reproduce_rows(tmp_path):
    from valverig.db import migrate

    url = f"sqlite:///{tmp_path / 'c.db'}"
    engine = make_engine(url)
    migrate.upgrade(engine)
    factory = make_sessionmaker(engine)
    with transaction(factory) as s:
        cid = campaign_setup.create(
            s, name="must reproduce", profile_id=None, builtin=None, device_id=None,
            job_id=None, strategies=["pressure_limitation"],
            perturbations=list(MUST_REPRODUCE_KEYS), samples_per_row=3, seed=11,
            sequence=None, rig_name=None, rig_parameters=None, chunk_size=4,
            control_rate_hz=500.0, created_by="test").id
    run_workers(url, n=1, threads=2)
    with factory() as s:
        row = svc.get(s, cid, full=True)
        assert row.status == "finished"
        assert row.definition["sequence"][0]["type"] == "stroke"  # the default sequence
        res = svc.results(s, row)
    engine.dispose()
    assert [r["key"] for r in res["rows"]] == list(MUST_REPRODUCE_KEYS)
    assert res["nominal"]["pressure_limitation"]["stable"]
    for r in res["rows"]:
        b = r["pressure_limitation"]
        assert b["samples"] == 3
        assert b["unstable_count"] == 0, r["parameter"]
        assert not any(e["unstable"] for e in b["extremes"]), r["parameter"]
        # reported beside the paper's verdict, not asserted against it
        assert b["verdict"] in VERDICTS and b["paper_verdict"] in VERDICTS
        assert b["degradation_median_pct"] is not None
