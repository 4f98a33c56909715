"""Camera sources chosen by URL (v4l2://, depthai://, file://, mock://)."""
