//! unigesture-models
