//! unigesture-data
