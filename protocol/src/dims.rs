//! Fixed dimensions of the protocol: the size of one action and the most physics
//! domains a run may use. The wire headers reserve room by these.

/// Dimension of the arm action: one normalised torque command per Panda joint.
pub const ACTION_DIM: usize = 7;

/// Largest number of physics domains (D) one run may use.
pub const MAX_DOMAINS: usize = 16;
