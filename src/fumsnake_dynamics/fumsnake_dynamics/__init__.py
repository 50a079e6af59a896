"""fumsnake_dynamics."""
