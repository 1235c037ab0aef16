"""Helpers shared by the benchmark scripts: machine description, peak RSS, result files."""

from __future__ import annotations

import json
import os
import platform
import resource
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}"


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def write(name: str, rows: list[dict]) -> None:
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps({"machine": machine(), "rows": rows},
                                                     indent=2) + "\n")
    for r in rows:
        print(f"{r['figure']:<60} {r['value']:<28} goal {r['goal']:<22} "
              f"{'MET' if r['met'] else 'NOT MET'}")


def free_port() -> int:
    """A free TCP port on loopback (the benchmarks' servers listen on 127.0.0.1 only)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def multicast_channel() -> str:
    """A loopback multicast group and port of its own (``udp_multicast`` channel)."""
    import random

    r = random.Random()
    return f"239.74.{r.randrange(1, 250)}.{r.randrange(1, 250)}:{r.randrange(20000, 60000)}"


def seeded_sqlite(path: str):
    """A migrated SQLite database at ``path`` with the demo data: (url, sessionmaker)."""
    from valverig import demo
    from valverig.db.migrate import upgrade
    from valverig.db.session import make_engine, make_sessionmaker, transaction

    url = f"sqlite:///{path}"
    engine = make_engine(url)
    upgrade(engine)
    sm = make_sessionmaker(engine)
    with transaction(sm) as s:
        demo.seed(s)
    return url, sm
