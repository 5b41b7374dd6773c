"""The execution room: a matrix YAML file to committed, fingerprinted records.

Three rooms inside it, each opening with what it owns and may import:
- `orchestrator.matrix`: the matrix language (schema, resolution, expansion into a job graph
  with content ids, `--explain`, the search block's space), over `intact.axes`;
- `orchestrator.store`: the store on a directory or a bucket (layout, commits, the done index,
  the ledger, the lock, the records' schema, compaction);
- `orchestrator.executors`: what runs a job graph against a store (serial, Ray), behind one
  interface and one registry keyed by a matrix's `executor:`.
Beside them: the commands (`commands`, `store_commands`, `submit`), the search driver
(`search`), MLflow tracking (`tracking`), progress (`monitor`), status (`status`) and device
choice (`devices`). Nothing here imports the results room or the console script."""
