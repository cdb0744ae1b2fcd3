"""Methods that need no training: trivial floors (center, random) and classical matchers
(normalised cross-correlation, SIFT with RANSAC), all behind ``ul14 predict --method``."""
