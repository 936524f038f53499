//! The mosaicking engine of the thesis (section 4): corners, point trackers, RANSAC, rigid fit, pose composition, rough mosaicking.
