"""Built-in scene sources: ``synthetic`` (procedural apartments) and ``avd`` (AVD folders)."""
