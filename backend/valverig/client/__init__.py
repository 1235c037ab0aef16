"""The Python client of valverig's REST API, for scripts and automated acceptance tests
(:mod:`valverig.client.http`), and a run's results as JUnit XML and an OpenHTF-style record
(:mod:`valverig.client.records`)::

    from valverig.client import Client

    with Client("http://127.0.0.1:8000", token="vr_...") as api:
        run = api.queue_run(1, serial="SN-0042")
        run = api.wait(run.id, timeout_s=600)
        print(run.verdict, api.run_url(run.id))
"""

from .http import ApiError, Client, ClientError, ServerUnreachable, WaitTimeout
from .records import exit_status, junit_xml, openhtf_record

__all__ = ["ApiError", "Client", "ClientError", "ServerUnreachable", "WaitTimeout",
           "exit_status", "junit_xml", "openhtf_record"]
