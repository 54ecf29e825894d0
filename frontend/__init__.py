"""What the operator sees: the viser 3D page and the static pages served at ``/``.

>>> from frontend import mount_static, start_viewer
>>> mount_static(app)                  # the static pages on the API's FastAPI app
>>> handle = start_viewer(settings)    # the 3D page next to it

Both talk to the service only through its REST API (``/api/v1``), like any client.
"""

from ._web import mount_static as mount_static
from .viewer import ViewerHandle as ViewerHandle
from .viewer import start_viewer as start_viewer
