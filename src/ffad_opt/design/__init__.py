"""Input design: excitations chosen to shrink the predicted flutter-speed interval of the next
test point (Fisher information of orthogonal multisines, harmonic-power allocation, phases,
excitation files and the RAPTRS export; docs/input-design.md)."""
