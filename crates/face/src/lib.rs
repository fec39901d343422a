//! unigesture-face
