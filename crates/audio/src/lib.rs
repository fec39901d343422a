//! unigesture-audio
