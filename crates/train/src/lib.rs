//! unigesture-train
