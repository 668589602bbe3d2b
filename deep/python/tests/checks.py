"""The runner of the check scripts in this directory (no pytest needed): runs every
check, reports each as ok/FAIL with its traceback, and returns the exit status."""

import traceback


def run(checks):
    """`checks`: functions, or (label, function) pairs. Returns 1 if any failed, else 0."""
    failed = 0
    for check in checks:
        label, fn = check if isinstance(check, tuple) else (check.__name__, check)
        try:
            fn()
            print(f"ok   {label}")
        except Exception:  # noqa: BLE001 - report every failure, then exit nonzero
            failed += 1
            print(f"FAIL {label}\n{traceback.format_exc()}")
    print(f"{len(checks) - failed}/{len(checks)} checks passed")
    return 1 if failed else 0
