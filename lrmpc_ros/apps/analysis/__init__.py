"""Power-sharing analysis of multi-DG runs (summary and report sections)."""
