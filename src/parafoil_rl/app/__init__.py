"""The user-facing application: the CLI, its commands, figures and reports."""
