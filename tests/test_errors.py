"""The shared vocabulary of failure (issue 16): one Issue, one error base for physics and
service errors, one mapping of a physics error onto a request's fields."""

from __future__ import annotations

from valverig import errors
from valverig.db.errors import InvalidError, NotFoundError, ServiceError, invalid
from valverig.physics import errors as physics_errors
from valverig.physics.errors import PhysicsError, ProfileError, SequenceError


def test_physics_and_service_errors_share_one_base_and_one_issue():
    assert physics_errors.Issue is errors.Issue
    for cls in (PhysicsError, ProfileError, ServiceError, NotFoundError):
        assert issubclass(cls, errors.ValverigError)
    # a physics error stays a ValueError (callers catch it as one); a service error is none
    assert issubclass(SequenceError, ValueError) and not issubclass(ServiceError, ValueError)
    err = ProfileError("no torque")
    assert err.issues == [errors.Issue((), "no torque")] and str(err) == "input: no torque"
    svc = NotFoundError([errors.Issue(("run_id",), "run 3 does not exist")], where="path")
    assert str(svc) == "run_id: run 3 does not exist" and svc.where == "path"


def test_invalid_locates_a_physics_error_in_the_request():
    err = SequenceError([errors.Issue((0, "target_deg"), "too large"),
                         errors.Issue((1,), "unknown step")])
    out = invalid(err, "sequence")
    assert isinstance(out, InvalidError) and out.status_code == 422
    assert out.type == "value_error" and out.where == "body" and out.ctx is None
    assert [(i.loc, i.reason) for i in out.issues] == [
        (("sequence", 0, "target_deg"), "too large"), (("sequence", 1), "unknown step")]
    out = invalid(err, at=("job_id",), says="job 3: ", where="path", type="not_runnable",
                  ctx={"rig": "sim-1"})
    assert [(i.loc, i.reason) for i in out.issues] == [
        (("job_id",), "job 3: too large"), (("job_id",), "job 3: unknown step")]
    assert (out.where, out.type, out.ctx) == ("path", "not_runnable", {"rig": "sim-1"})


def test_invalid_keeps_a_csv_issues_line_and_column():
    err = ProfileError([errors.Issue(("csv",), "not a number", line=4,
                                     column="opening_torque_nm")])
    (issue,) = invalid(err, type="csv_error").issues
    assert (issue.line, issue.column, issue.loc) == (4, "opening_torque_nm", ("csv",))
