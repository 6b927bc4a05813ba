// Validate glTF files with the Khronos glTF-Validator; prints one JSON line per file:
// {"file", "errors", "warnings", "infos", "hints", "messages": [{code, severity, pointer, message}]}.
// usage: node tools/js/validate.js FILE...   (after tools/js/setup.sh)
"use strict";
const fs = require("fs");
const path = require("path");
const validator = require(path.join(__dirname, "../../build/js/node_modules/gltf-validator"));

async function main() {
  for (const file of process.argv.slice(2)) {
    const bytes = new Uint8Array(fs.readFileSync(file));
    const report = await validator.validateBytes(bytes, { uri: file, maxIssues: 200 });
    const issues = report.issues;
    console.log(JSON.stringify({
      file, errors: issues.numErrors, warnings: issues.numWarnings, infos: issues.numInfos,
      hints: issues.numHints, validatorVersion: report.validatorVersion,
      messages: issues.messages.map((m) => ({ code: m.code, severity: m.severity, pointer: m.pointer, message: m.message })),
    }));
  }
}
main().catch((e) => { console.error(e); process.exit(1); });
