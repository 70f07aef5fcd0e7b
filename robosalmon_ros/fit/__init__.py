"""``robosalmon fit``: model parameters fitted to recorded runs (recording, segments, estimate,
report). Above bag/ and interface/, below commands/."""
