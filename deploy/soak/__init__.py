"""The long realtime run: ``cmd`` (``lola soak``) and ``stall_probe`` (whole-machine stalls, and
the loop's deadline misses attributed to them)."""
