"""Recordings of failures (Rerun .rrd), suggested error categories and the label store."""
