// Validates glTF/GLB files with the Khronos glTF-Validator and prints one JSON line per file:
// {"file", "errors", "warnings", "infos", "hints", "messages", "info"}. Exits 0 when every file
// was read (whatever the validator found: the caller judges the counts), 1 otherwise.
// Usage: node validate.mjs FILE...
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

let failed = false;
for (const file of process.argv.slice(2)) {
  try {
    const bytes = new Uint8Array(await readFile(file));
    const report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 100,
      // Only self-contained files are written: an external resource is a finding, not a read.
      externalResourceFunction: (uri) =>
        Promise.reject(new Error(`external resource ${uri} not allowed`)),
    });
    const issues = report.issues;
    console.log(
      JSON.stringify({
        file,
        errors: issues.numErrors,
        warnings: issues.numWarnings,
        infos: issues.numInfos,
        hints: issues.numHints,
        messages: issues.messages,
        info: report.info,
      }),
    );
  } catch (e) {
    failed = true;
    console.log(JSON.stringify({ file, failure: String(e) }));
  }
}
process.exit(failed ? 1 : 0);
