"""The web viewer of recordings and live runs, and the MCAP export (``smartswarm view``, ``smartswarm export``)."""
