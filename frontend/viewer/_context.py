"""What a panel of the operator page may use of the page: small contexts, not the app.

Each panel is built with the narrowest :class:`typing.Protocol` that covers what it does,
so what it can touch is written down here and a test can hand it a small fake.
:class:`~._app.OperatorApp` implements all of them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np
    import viser
    from numpy.typing import NDArray

    from ._client import ApiClient
    from ._display import DisplayDetail
    from ._roi import RoiEditor
    from ._scene import RobotView


class PanelContext(Protocol):
    """Every panel: the viser server to build its GUI on and the page's worker thread."""

    @property
    def server(self) -> viser.ViserServer: ...

    def run_action(self, name: str, fn: Callable[[], None], event: Any = None) -> None:
        """Run ``fn`` on the worker thread, acting as ``event``'s operator; errors go to the
        status line."""
        ...


class DisplayContext(PanelContext, Protocol):
    """The *Display* panel: also whether the capture cloud is to be shown now."""

    @property
    def cloud_visible(self) -> bool:
        """False while the operator draws a region on the image board (it hides the cloud)."""
        ...


class TwinHistoryContext(PanelContext, Protocol):
    """The *Earlier twins* panel: also the API, the status line and the part's QR payload."""

    @property
    def api(self) -> ApiClient: ...

    @property
    def qr_payload(self) -> str:
        """The *Part QR* field, stripped (``""`` when empty)."""
        ...

    def set_status(self, text: str, *, error: bool = False) -> None: ...


class SessionContext(TwinHistoryContext, Protocol):
    """The *Session* panel: also the scene and station on screen (to draw in its frame)."""

    @property
    def scene_name(self) -> str:
        """The simulated scene chosen in the *Cell* panel."""
        ...

    @property
    def station(self) -> int:
        """The robot station chosen in the *Cell* panel."""
        ...


class WorkflowContext(SessionContext, Protocol):
    """The plan, scan and twin panels: also the capture, region, cell choice and robots."""

    @property
    def capture_id(self) -> str | None:
        """The capture shown, ``None`` before one is taken."""
        ...

    @property
    def roi(self) -> RoiEditor | None:
        """The region drawn on the capture, ``None`` before one is taken."""
        ...

    @property
    def part_id(self) -> str | None:
        """The part of the last capture (from its QR payload), if any."""
        ...

    @property
    def robot(self) -> RobotView:
        """The robot following the live joint states."""
        ...

    @property
    def ghost(self) -> RobotView:
        """The translucent robot showing a plan's start configuration."""
        ...

    @property
    def display(self) -> DisplayDetail:
        """The *Display* panel, which draws meshes within its budget."""
        ...

    def progress_status(self, what: str) -> Callable[[dict[str, Any]], None]:
        """An event handler writing a job's progress events to the status line."""
        ...

    def end_drawing(self) -> None:
        """Leave region drawing: hide the image board, show the cloud again."""
        ...

    def view_overview(self, target: NDArray[np.float64]) -> None:
        """Put every client's view behind and above the robot, looking at ``target`` (3,)."""
        ...
