"""Other physics engines to run our plants and controllers on (an independent check)."""
