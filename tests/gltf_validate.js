// Validate a .glb with the Khronos glTF validator (npm package gltf-validator); prints the JSON report.
// Usage: NODE_PATH=<folder with node_modules> node tests/gltf_validate.js FILE.glb
const fs = require("fs");
const validator = require("gltf-validator");
const file = process.argv[2];
validator.validateBytes(new Uint8Array(fs.readFileSync(file)), { uri: file, maxIssues: 100 })
  .then((report) => { console.log(JSON.stringify(report)); })
  .catch((error) => { console.error(String(error)); process.exit(2); });
