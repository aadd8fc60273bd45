"""One router per resource: status, control, stream, mocap, recordings."""
