"""Motion capture: overhead video -> marker tracks -> forward speed (built in the mocap issue)."""
