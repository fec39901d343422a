//! unigesture-motion: body motion formats and math.
//!
//! - [`rotation`]: every rotation conversion (Euler in any BVH order ↔ matrix ↔ quaternion
//!   ↔ continuous 6D, slerp). Everything else calls it.
//! - [`bvh`]: BVH read/write for any hierarchy, tolerant of real files' lies, strict about
//!   what it cannot read (errors name file and line).
//! - [`skeleton`]: the skeleton, the embedded BEAT skeleton, forward kinematics, joint subsets.
//! - [`resample`]: frame-rate conversion (linear positions, slerp rotations).
//! - [`body`]: the 453-d body representation of SPEC §3 and its inverse to BVH.

#![forbid(unsafe_code)]

pub mod body;
pub mod bvh;
pub mod resample;
pub mod rotation;
pub mod skeleton;

pub use body::{body_dim, BodyMotion, BEAT_JOINTS, BODY_DIM};
pub use bvh::{Bvh, BvhError, BvhWarning, BvhWarningKind, Channel, InvalidBvh, Joint};
pub use rotation::{EulerOrder, Mat3, Quat};
pub use skeleton::{beat_bvh, beat_skeleton, JointSubset, MotionError, Skeleton, BEAT_UPPER_BODY};
