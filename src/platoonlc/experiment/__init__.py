"""The 200-scene experiment of the paper (Section 5.2, Table 3): runner, store, report."""
