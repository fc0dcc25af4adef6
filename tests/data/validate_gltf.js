// Validate a glTF/GLB with the Khronos glTF-Validator (npm `gltf-validator`): node validate_gltf.js FILE
// (run with NODE_PATH pointing at the node_modules that holds gltf-validator).
const v = require('gltf-validator'); const fs = require('fs');
const f = process.argv[2];
v.validateBytes(new Uint8Array(fs.readFileSync(f))).then(r => {
  console.log(JSON.stringify({validator: r.validatorVersion, errors: r.issues.numErrors, warnings: r.issues.numWarnings, infos: r.issues.numInfos, hints: r.issues.numHints, messages: r.issues.messages.map(m => m.code + ' ' + m.pointer + ': ' + m.message)}, null, 1));
}).catch(e => { console.error(e); process.exit(2); });
