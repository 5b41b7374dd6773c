"""The executors room: what runs a matrix's job graph against a store.

Placeholder: filled by the executors' interface."""
