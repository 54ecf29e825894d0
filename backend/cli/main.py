"""Entry point of the ``hullscan`` console script.

Each command group lives in its own module; heavy imports happen inside the
commands so ``hullscan --help`` stays fast.
"""

from __future__ import annotations

import typer

from . import artifacts as artifacts_cli
from . import calibrate as calibrate_cli
from . import capture as capture_cli
from . import csfa as csfa_cli
from . import db as db_cli
from . import export as export_cli
from . import jobs as jobs_cli
from . import plan as plan_cli
from . import regate as regate_cli
from . import report as report_cli
from . import robot as robot_cli
from . import scan as scan_cli
from . import serve as serve_cli
from . import session as session_cli
from . import stitch as stitch_cli
from . import tap as tap_cli
from . import users as users_cli
from . import worker as worker_cli

app = typer.Typer(
    name="hullscan",
    help="Robotic NDT inspection of large parts without a digital twin.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # help texts carry units in brackets ("[m]"), which rich markup would swallow
    rich_markup_mode=None,
)
app.add_typer(artifacts_cli.app, name="artifacts", help="The artifact store: gc.")
app.add_typer(db_cli.app, name="db", help="Database migrations.")
app.add_typer(jobs_cli.app, name="jobs", help="Submit, list, show and cancel jobs.")
app.add_typer(robot_cli.app, name="robot", help="Robot description and tool calibration.")
app.add_typer(session_cli.app, name="session", help="Sessions: stations, captures, stitching.")
app.add_typer(users_cli.app, name="users", help="Users: tokens and roles.")
app.add_typer(export_cli.app, name="export", help="Export a scan: Open NDE (.nde).")
serve_cli.register(app)
worker_cli.register(app)
plan_cli.register(app)
scan_cli.register(app)
tap_cli.register(app)
csfa_cli.register(app)
regate_cli.register(app)
report_cli.register(app)
stitch_cli.register(app)
capture_cli.register(app)
calibrate_cli.register(app)


def _add_sim() -> None:
    from sim.cli import app as sim_app

    app.add_typer(sim_app, name="sim", help="The simulated inspection cell.")


_add_sim()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
