"""The embedded simulator: procedural apartments, rendering, navigation and the ObjectNav task."""
