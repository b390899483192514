// Validate glTF/GLB files with the Khronos glTF-Validator; print one JSON report per file.
// usage: node validate_gltf.cjs FILE...   -> stdout: {"FILE": {"errors": n, "warnings": n, "codes": {...}}, ...}
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

async function validate(file) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        const full = path.resolve(path.dirname(file), decodeURIComponent(uri));
        fs.readFile(full, (err, data) => (err ? reject(err.toString()) : resolve(new Uint8Array(data))));
      }),
  });
  const codes = {};
  for (const m of report.issues.messages) {
    const key = `${["error", "warning", "info", "hint"][m.severity]}:${m.code}`;
    codes[key] = (codes[key] || 0) + 1;
  }
  return {
    errors: report.issues.numErrors,
    warnings: report.issues.numWarnings,
    codes,
    messages: report.issues.messages.filter((m) => m.severity === 0).slice(0, 20),
  };
}

(async () => {
  const out = {};
  for (const file of process.argv.slice(2)) {
    try {
      out[file] = await validate(file);
    } catch (e) {
      out[file] = { errors: 1, warnings: 0, codes: { "error:VALIDATOR_FAILED": 1 }, messages: [String(e)] };
    }
  }
  process.stdout.write(JSON.stringify(out));
})();
