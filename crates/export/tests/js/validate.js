// Validate one .gltf/.glb with the Khronos glTF validator; prints the JSON report on stdout.
// Usage: node validate.js FILE   (run `npm ci` in this folder first)
"use strict";
const fs = require("fs");
const validator = require("gltf-validator");
const file = process.argv[2];
const bytes = new Uint8Array(fs.readFileSync(file));
validator
  .validateBytes(bytes, { uri: file, maxIssues: 200 })
  .then((report) => process.stdout.write(JSON.stringify(report)))
  .catch((e) => {
    process.stderr.write(String(e && e.stack ? e.stack : e) + "\n");
    process.exit(2);
  });
