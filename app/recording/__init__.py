"""Recording: the flight recorder, its crash-safe journal, the flight library, log files, export and reports."""
