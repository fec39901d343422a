//! unigesture-export
