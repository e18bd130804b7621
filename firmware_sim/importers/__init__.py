"""Real drives as device streams: rtklibexplorer drive 0708 and the WID car trials."""
