"""Placeholder."""
def diagnose(scene, passes, interior):
    return []
