"""CLI command modules; each imports ``freehorizon.cli`` apps and registers its commands."""
