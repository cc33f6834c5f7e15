// Builds the page: `node build.mjs OUTDIR` writes OUTDIR/app.js (+ .map),
// index.html and style.css: everything the daemon serves with --web-dir.
// Paths are resolved from this file, so it runs from any working directory.

import { build } from 'esbuild';
import { copyFile, mkdir } from 'node:fs/promises';
import { dirname, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const arg = process.argv[2];
if (!arg) {
  console.error('usage: node build.mjs OUTDIR');
  process.exit(2);
}
// OUTDIR is relative to the caller's cwd, like any command-line path.
const outDir = resolve(process.cwd(), arg);
const src = resolve(here, 'src');

await mkdir(outDir, { recursive: true });
const result = await build({
  entryPoints: [resolve(src, 'main.js')],
  outfile: resolve(outDir, 'app.js'),
  absWorkingDir: here,
  bundle: true,
  minify: true,
  sourcemap: true,
  target: 'es2020',
  format: 'esm',
  legalComments: 'eof',
  logLevel: 'warning',
  metafile: true,
});
await Promise.all(['index.html', 'style.css'].map((f) => copyFile(resolve(src, f), resolve(outDir, f))));

const bytes = Object.values(result.metafile.outputs).reduce((a, o) => a + o.bytes, 0);
console.log(`built ${outDir} (${(bytes / 1024).toFixed(0)} KiB incl. source map)`);
