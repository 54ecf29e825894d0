"""stitching stage."""
