"""The 3D operator page (viser), started by ``hullscan run``.

>>> handle = start_viewer(settings)   # returns at once; the page runs in its own threads
>>> handle.url
'http://127.0.0.1:8080'
>>> handle.stop()
"""

from ._server import ViewerHandle as ViewerHandle
from ._server import start_viewer as start_viewer
from .errors import ApiError as ApiError
from .errors import RoiEditError as RoiEditError
from .errors import ViewerError as ViewerError
