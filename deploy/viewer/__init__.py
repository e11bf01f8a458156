"""The web viewer of recordings and live runs (``smartswarm view``, ``run --view``) and the
MCAP export (``smartswarm export``)."""
