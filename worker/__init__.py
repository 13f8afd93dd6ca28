"""demcal's worker: claims queued calibrations and runs them against Yade."""
