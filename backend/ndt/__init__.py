"""ndt stage."""
