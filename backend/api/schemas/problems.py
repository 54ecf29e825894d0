"""The problem document (RFC 9457) as the OpenAPI document shows it, and ``responses=`` for it.

Routers pass :func:`problem_responses` for the problems only they know of (a 409 for a QR
payload already taken); :func:`backend.api.problems.document_problems` adds those every route
of a kind can answer with (401 without a credential, 413 for a body over its limit ...).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

PROBLEM_JSON = "application/problem+json"
PROBLEM_REF = "#/components/schemas/Problem"

PROBLEM_DESCRIPTIONS = {
    401: "No credential, or one that is not valid (users are configured).",
    403: "A reviewer's change, or a login cookie's change from another Origin.",
    404: "An id (or QR payload, digest) that names nothing.",
    409: "A conflict with the resource's state.",
    413: "The request body is larger than its limit.",
    422: "Malformed input: a body that cannot be read, or a field, parameter or file that "
    "does not validate (``errors`` names each).",
}
"""What each problem status means, as the OpenAPI document says it."""


class ProblemError(BaseModel):
    """One offending field of a problem."""

    loc: str = Field(description="Dotted path of the field: body.params.seconds, rgb.png ...")
    msg: str


class Problem(BaseModel):
    """An error (``application/problem+json``, RFC 9457)."""

    type: str = Field("about:blank")
    title: str
    status: int
    detail: str | None = None
    errors: list[ProblemError] | None = Field(None, description="Each offending field.")
    request_id: str | None = Field(None, description="Also the X-Request-ID header.")


def problem_response(status: int) -> dict[str, Any]:
    """The OpenAPI response object of a problem of ``status``."""
    return {
        "description": PROBLEM_DESCRIPTIONS.get(status, "A problem document."),
        "content": {PROBLEM_JSON: {"schema": {"$ref": PROBLEM_REF}}},
    }


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for a route or router that answers with problems of ``statuses``."""
    return {status: problem_response(status) for status in statuses}


def binary_response(*media_types: str, description: str = "The bytes.") -> dict[str, Any]:
    """The OpenAPI response object of a body of raw bytes in any of ``media_types``."""
    schema = {"type": "string", "format": "binary"}
    return {"description": description, "content": {m: {"schema": schema} for m in media_types}}
