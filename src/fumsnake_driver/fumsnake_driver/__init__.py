"""fumsnake_driver."""
