//! unigesture-encoders
