"""Drive the operator page's workflow from a script: capture → region → plan → scan.

Starts the API (inline workers, SQLite in a temporary directory) and the 3D operator page,
then runs the same actions the page's buttons run — over the REST API only — so you can
watch them in the browser: the capture's cloud appears, the region is outlined on the
image board, the planned path and the ghost start configuration are drawn, and the robot
moves live while the contact path grows.

Run::

    .venv/bin/python examples/02_operator/01_scripted_operator.py --scene hull_section

and open http://127.0.0.1:8080 (the API is on :8000). ``--no-scan`` stops after the plan,
``--seconds N`` keeps serving N seconds at the end (default: until Ctrl-C).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="hull_section")
    parser.add_argument("--station", type=int, default=0)
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--viewer-port", type=int, default=8080)
    parser.add_argument("--no-scan", action="store_true")
    parser.add_argument("--seconds", type=float, default=None)
    args = parser.parse_args(argv)

    import uvicorn

    from backend.api import create_app
    from backend.core.settings import Settings
    from backend.db import upgrade
    from frontend.viewer import start_viewer
    from sim.provider import SimCellProvider

    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(
            data_dir=Path(tmp), api_port=args.port, viewer_port=args.viewer_port, job_workers=1
        )
        upgrade(settings.resolved_database_url)
        server = uvicorn.Server(
            uvicorn.Config(
                create_app(settings), host="127.0.0.1", port=args.port, log_level="warning"
            )
        )
        threading.Thread(target=server.run, daemon=True).start()
        viewer = start_viewer(settings, cell=SimCellProvider())
        app = viewer.app
        print(f"operator page: {viewer.url}")
        try:
            app.last_action.result(timeout=120)  # connected, scene shown
            app.scene_dd.value = args.scene
            app.station_dd.value = str(args.station)
            app.last_action.result(timeout=120)
            app.run_action("capture", app._capture)
            app.last_action.result(timeout=300)
            assert app.roi is not None
            w, h = app.roi.width, app.roi.height
            app.roi.add_rectangle(0.42 * w, 0.40 * h, 0.52 * w, 0.52 * h)
            app._refresh_roi()
            print(app.roi.summary())
            app.run_action("plan", app.flow._plan)
            app.last_action.result(timeout=600)
            print(app.status.content)
            if not args.no_scan:
                app.run_action("scan", app.flow._scan)
                app.last_action.result(timeout=1800)
                print(app.status.content)
            end = time.monotonic() + args.seconds if args.seconds is not None else None
            while end is None or time.monotonic() < end:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            viewer.stop()
            server.should_exit = True


if __name__ == "__main__":
    main()
