"""Seeing a run: its Foxglove scene, the live view, the animation, the layout."""
