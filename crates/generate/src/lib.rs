//! unigesture-generate
