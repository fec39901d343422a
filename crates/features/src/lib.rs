//! unigesture-features
