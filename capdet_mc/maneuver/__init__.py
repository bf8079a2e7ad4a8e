"""One maneuver end to end: guidance, verification, the typed summary and the files of a solve folder."""
