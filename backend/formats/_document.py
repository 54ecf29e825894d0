"""What every file-format document model shares: strictness and one error wording.

A document model is the pydantic description of one file the project reads or writes
(``plan.json``, ``roi.json``, ``camera.json``). Readers turn the first validation error into
``"<file>.<path>: <message>"`` with :func:`first_error`, so a user sees which key is wrong
whichever file it is.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, ValidationError


class Document(BaseModel):
    """A strict, immutable document: unknown keys, NaN and infinity are refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def first_error(exc: ValidationError) -> tuple[str, str]:
    """``(dotted location, message)`` of the first error of a failed validation.

    The location is empty when the document itself (not one of its keys) is wrong; the
    message drops pydantic's ``"Value error, "`` prefix of a validator's own text.
    """
    err = exc.errors()[0]
    loc = ".".join(str(part) for part in err["loc"])
    return loc, str(err["msg"]).removeprefix("Value error, ")
