"""Recordings: ``recorder`` writes the group's traffic to MCAP (in-process or as the group's
recorder process), ``chunk_index_store`` keeps its writer's chunk indexes packed, ``mcap_read``
reads recordings back, cut ones and segments included."""
