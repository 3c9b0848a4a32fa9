def noop(task):
    """A task that does nothing: what is left is the driver's and the executor's cost."""
    return task
