"""One run (layer 3): the training loop, its runtime and stop request, the sacred record, the
metric store, a run directory's status and owner. Imports the agent and the bonus, never a
study or a report."""
