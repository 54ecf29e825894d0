"""reconstruction stage."""
