"""What the operator sees: the viser 3D page and the static pages served at ``/``."""
