"""Speed and quality benchmarks: `python -m benchmarks.NAME [--quick] [--json PATH]`."""
