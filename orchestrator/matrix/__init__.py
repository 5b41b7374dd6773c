"""The matrix language room: a matrix YAML file parsed and checked (`spec`), its names
resolved once against the science room's kinds (`resolve`), expanded into a typed job graph
whose ids are content hashes (`graph`), and explained job by job (`explain`). The axes it
knows are declared once, in `intact.axes`.

It may import the science room's kind interface (`intact.kinds`, `intact.builtin_kinds`,
`intact.provenance`, `intact.axes`) and `orchestrator.devices`; never the store, the
executors, tracking or the commands, which all read what it produces."""
