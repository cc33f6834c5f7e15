// The Khronos glTF Validator (npm gltf-validator, pinned in package.json) over GLB files:
//   node test/validate_glb.mjs FILE.glb [FILE.glb ...]
// Prints each file's counts and every error (and warning, with --warnings), and exits 1 if any
// file has an error. The C++ tests run it on scene.glb (tests/unit/outputs_test.cpp).
import { readFileSync } from 'node:fs';
import validator from 'gltf-validator';

const files = process.argv.slice(2).filter((a) => !a.startsWith('--'));
const showWarnings = process.argv.includes('--warnings');
let failed = false;
for (const file of files) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
    maxIssues: 100,
  });
  const { numErrors, numWarnings, numInfos, numHints, messages } = report.issues;
  console.log(`${file}: ${numErrors} errors, ${numWarnings} warnings, ${numInfos} infos, ${numHints} hints`);
  for (const m of messages)
    if (m.severity === 0 || (showWarnings && m.severity <= 2))
      console.log(`  ${['error', 'warning', 'info'][m.severity]} ${m.code} at ${m.pointer ?? ''}: ${m.message}`);
  if (numErrors > 0) failed = true;
}
process.exit(failed ? 1 : 0);
