"""`hullscan users`: make a user's token and the settings entry that accepts it."""

from __future__ import annotations

import hashlib
import json
import secrets
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True)


@app.command("add")
def add(
    name: Annotated[str, typer.Argument(help="The user's name, recorded on what they do.")],
    role: Annotated[str, typer.Option(help="operator (runs the cell) or reviewer (reads).")] = (
        "operator"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Print a new random token for NAME and the HULLSCAN_USERS entry with its digest.

    Give the token to the user; put the entry (never the token) in the service's settings.
    """
    from pydantic import ValidationError

    from backend.core.settings import Settings, UserEntry

    token = secrets.token_urlsafe(32)
    try:
        entry = UserEntry(
            name=name,
            role=role,
            token_sha256=hashlib.sha256(token.encode()).hexdigest(),
        )
        Settings(users=[entry])
    except ValidationError as exc:
        problems = "; ".join(e["msg"] for e in exc.errors())
        typer.echo(f"hullscan users add: {problems}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        typer.echo(json.dumps({"token": token, "entry": entry.model_dump()}))
        return
    typer.echo(f"token for {name} (shown once; give it to them): {token}")
    typer.echo("settings entry (add it to the HULLSCAN_USERS list):")
    typer.echo(json.dumps(entry.model_dump()))
