"""Datasets: Arrow/parquet files that tools we did not write can read."""
