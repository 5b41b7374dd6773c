"""The console script `intact`: the composition root that wires the three rooms together
(`cli.main`). No room imports it."""
