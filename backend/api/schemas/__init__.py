"""Request and response models of the REST API, one module per resource.

The input types shared by all of them (:data:`SafeStr`, :data:`IdStr`, :data:`JsonParams`)
live in :mod:`.constraints`.
"""

from .constraints import IdStr as IdStr
from .constraints import JsonParams as JsonParams
from .constraints import SafeStr as SafeStr
