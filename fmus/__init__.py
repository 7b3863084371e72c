"""The FMI glue: thin pythonfmu adapters, the C layer, and the build of every kind of FMU."""

if __package__.partition(".")[0] != "stage6dof" and not __package__.startswith("stage6dof_v"):
    raise ImportError(f"import this package as stage6dof.{__package__}, not as {__package__} (one name per module)")
