"""The matrix language room: a matrix YAML file parsed and checked against its schema
(`spec`), its names resolved once against the science room's kinds (`resolve`, with the
`search:` block's space in `search_space`), both run by `load`; the result expanded into a
typed job graph whose ids are content hashes (`graph`) and explained job by job
(`explain`). Every axis it knows is declared once, in `intact.axes`.

It may import the science room's kind interface (`intact.kinds`, `intact.builtin_kinds`,
`intact.provenance`, `intact.axes`) and `orchestrator.devices`; `load` checks the
`executor:` block against the executors' registry (`orchestrator.executors`, which imports
no executor), and `explain` reads the store (what is done). It never imports an executor,
tracking or the commands, which all read what it produces."""
