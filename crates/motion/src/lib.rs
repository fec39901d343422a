//! unigesture-motion
