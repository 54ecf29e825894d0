"""Job submission and health under load, SQLite vs PostgreSQL.

Starts a real server (``uvicorn backend.api:create_app --factory`` subprocess, inline job
backend) per database, fires ``--n`` ``POST /api/v1/jobs`` (``selftest.sleep`` with zero
seconds) from ``--clients`` threads while one more client probes ``GET /healthz`` back to
back (its latency under that load is the health figure), and as a same-run baseline the same
number of ``GET /healthz`` from the same clients on an idle server. Then it waits until
every job ran and checks each succeeded exactly once. Goals (security issue, item 6):
``/healthz`` p99 ≤ 20 ms under the load, ``POST /jobs`` p95 ≤ 50 ms.

Run: ``.venv/bin/python bench/api.py`` (prints a table, writes bench/results/api.json).
Traffic goes to 127.0.0.1 only. PostgreSQL is skipped when not reachable.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results" / "api.json"
POSTGRES_URL = os.environ.get(
    "HULLSCAN_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


HEALTH_P99_GOAL_MS = 20.0
SUBMIT_P95_GOAL_MS = 50.0


class _Prober:
    """``GET /healthz`` back to back on one connection, in a thread, until stopped."""

    def __init__(self, base: str) -> None:
        self.latencies: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(base,), daemon=True)

    def _run(self, base: str) -> None:
        with httpx.Client(base_url=base, timeout=60) as c:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                c.get("/healthz").raise_for_status()
                self.latencies.append(time.perf_counter() - t0)
                time.sleep(0.002)

    def __enter__(self) -> _Prober:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(60)

    def summary(self) -> dict[str, Any]:
        return {
            "n": len(self.latencies),
            "p50_ms": 1000 * _pct(self.latencies, 0.50),
            "p99_ms": 1000 * _pct(self.latencies, 0.99),
            "max_ms": 1000 * max(self.latencies),
        }


def _fire(base: str, n: int, clients: int, method: str, path: str, body: Any) -> dict[str, Any]:
    latencies: list[float] = []
    ids: list[str] = []

    # One shared pool of `clients` keep-alive connections (httpx.Client is thread-safe); a
    # client per request would measure TLS-context setup in this process, not the server.
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    client = httpx.Client(base_url=base, timeout=60, limits=limits)

    def one(_: int) -> tuple[float, str | None]:
        t0 = time.perf_counter()
        r = client.request(method, path, json=body)
        dt = time.perf_counter() - t0
        r.raise_for_status()
        return dt, (r.json().get("id") if method == "POST" else None)

    t0 = time.perf_counter()
    with client, ThreadPoolExecutor(clients) as ex:
        for dt, job_id in ex.map(one, range(n)):
            latencies.append(dt)
            if job_id:
                ids.append(job_id)
    wall = time.perf_counter() - t0
    return {
        "n": n,
        "p50_ms": 1000 * _pct(latencies, 0.50),
        "p95_ms": 1000 * _pct(latencies, 0.95),
        "mean_ms": 1000 * statistics.fmean(latencies),
        "throughput_per_s": n / wall,
        "ids": ids,
    }


def _bench_db(name: str, url: str, n: int, clients: int, data_dir: Path) -> dict[str, Any]:
    from backend.db import upgrade

    upgrade(url)
    port = _free_port()
    env = dict(
        os.environ,
        HULLSCAN_DATABASE_URL=url,
        HULLSCAN_DATA_DIR=str(data_dir),
        HULLSCAN_JOB_BACKEND="inline",
        HULLSCAN_JOB_WORKERS="2",
        HULLSCAN_AUTH_TOKENS="[]",
    )
    cmd = [sys.executable, "-m", "uvicorn", "backend.api:create_app", "--factory"]
    cmd += ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"]
    server = subprocess.Popen(cmd, cwd=REPO, env=env)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                raise RuntimeError(f"server on {name} did not become ready")
            time.sleep(0.2)
        baseline = _fire(base, n, clients, "GET", "/healthz", None)
        body = {"kind": "selftest.sleep", "params": {"seconds": 0, "steps": 1}}
        with _Prober(base) as prober:
            submit = _fire(base, n, clients, "POST", "/api/v1/jobs", body)
        health = prober.summary()
        t0 = time.perf_counter()
        with httpx.Client(base_url=base, timeout=60) as c:
            while True:
                page = c.get("/api/v1/jobs", params={"state": ["queued", "running"], "limit": 1})
                if page.json()["count"] == 0 or time.perf_counter() - t0 > 300:
                    break
                time.sleep(0.2)
            drain_s = time.perf_counter() - t0
            jobs = c.get("/api/v1/jobs", params={"limit": 1000}).json()["data"]
        by_id = {j["id"]: j for j in jobs}
        ok = sum(
            1
            for i in submit["ids"]
            if by_id.get(i, {}).get("state") == "succeeded" and by_id[i]["attempts"] == 1
        )
    finally:
        server.terminate()
        server.wait(30)
    submit.pop("ids")
    baseline.pop("ids")
    return {
        "database": name,
        "submit": submit,
        "healthz_baseline": baseline,
        "healthz_under_load": health,
        "goals_met": {
            "healthz_p99": health["p99_ms"] <= HEALTH_P99_GOAL_MS,
            "submit_p95": submit["p95_ms"] <= SUBMIT_P95_GOAL_MS,
        },
        "p50_ratio_vs_healthz": submit["p50_ms"] / baseline["p50_ms"],
        "drain_s": drain_s,
        "executed_exactly_once": ok,
        "submitted": n,
    }


def _postgres_schema() -> tuple[str, Any] | None:
    import sqlalchemy as sa

    try:
        engine = sa.create_engine(POSTGRES_URL)
        schema = f"bench_{uuid.uuid4().hex[:10]}"
        with engine.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    except Exception as exc:
        print(f"PostgreSQL not reachable ({type(exc).__name__}); skipped")
        return None

    def drop() -> None:
        with engine.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        engine.dispose()

    sep = "&" if "?" in POSTGRES_URL else "?"
    return f"{POSTGRES_URL}{sep}options=-csearch_path%3D{schema}", drop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=400, help="submissions per database")
    parser.add_argument("--clients", type=int, default=20, help="concurrent clients")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        rows.append(
            _bench_db("sqlite", f"sqlite:///{tmp}/bench.db", args.n, args.clients, Path(tmp))
        )
        pg = _postgres_schema()
        if pg is not None:
            url, drop = pg
            try:
                rows.append(_bench_db("postgresql", url, args.n, args.clients, Path(tmp)))
            finally:
                drop()
    header = (
        f"{'database':<11} {'p50 ms':>8} {'p95 ms':>8} {'mean ms':>8} {'req/s':>7} "
        f"{'idle hz p50':>11} {'load hz p50':>11} {'load hz p99':>11} {'drain s':>8} "
        f"{'exactly once':>13}"
    )
    print(f"job submission, {args.n} requests from {args.clients} concurrent clients")
    print(header)
    for r in rows:
        s, b, h = r["submit"], r["healthz_baseline"], r["healthz_under_load"]
        print(
            f"{r['database']:<11} {s['p50_ms']:>8.1f} {s['p95_ms']:>8.1f} {s['mean_ms']:>8.1f} "
            f"{s['throughput_per_s']:>7.0f} {b['p50_ms']:>11.1f} {h['p50_ms']:>11.1f} "
            f"{h['p99_ms']:>11.1f} {r['drain_s']:>8.1f} "
            f"{r['executed_exactly_once']:>6}/{r['submitted']:<6}"
        )
        goals = ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in r["goals_met"].items())
        print(
            f"{'':<11} goals: healthz p99 <= {HEALTH_P99_GOAL_MS:g} ms, submit p95 <= "
            f"{SUBMIT_P95_GOAL_MS:g} ms: {goals}"
        )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    meta = {"n": args.n, "clients": args.clients, "cpus": os.cpu_count()}
    RESULTS.write_text(json.dumps({"config": meta, "results": rows}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
