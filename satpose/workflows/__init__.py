"""End-to-end workflows built from the stages (the demo)."""
