//! unigesture-eval
