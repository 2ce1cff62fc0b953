"""Analysis of results (metrics, finite-time signature)."""
