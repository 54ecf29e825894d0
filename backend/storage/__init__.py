"""Content-addressed artifact store (images, point clouds, telemetry, meshes).

Rows in the database reference artifacts by their sha256 digest; the bytes live here.
Files no row references (a write whose transaction failed) are removed by
:func:`remove_unreferenced` (``hullscan artifacts gc``).
"""

from ._errors import ArtifactNotFoundError as ArtifactNotFoundError
from ._errors import ArtifactTooLargeError as ArtifactTooLargeError
from ._errors import InvalidDigestError as InvalidDigestError
from ._errors import StorageError as StorageError
from ._gc import DEFAULT_GRACE_S as DEFAULT_GRACE_S
from ._gc import GcReport as GcReport
from ._gc import remove_unreferenced as remove_unreferenced
from ._store import CHUNK_SIZE as CHUNK_SIZE
from ._store import ArtifactInfo as ArtifactInfo
from ._store import ArtifactStore as ArtifactStore
from ._store import validate_digest as validate_digest
