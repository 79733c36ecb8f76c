"""Taking a trained assistant out of EcoAssist: deployable artifacts (docs/ARCHITECTURE.md)."""
