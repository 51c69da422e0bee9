// Build the dashboard, or build and run its unit tests.
//
//   node build.mjs        src/main.ts -> dist/main.js (+ style.css, index.html), minified, with source maps,
//                         and Swagger UI's files (npm swagger-ui-dist) -> dist/docs-assets/ for /docs
//   node build.mjs test   test/**/*.test.ts -> bundled into node_modules/.cache, run with `node --test`
//
// esbuild only strips types; `npm run check` (tsc --noEmit) does the type checking.

import { spawnSync } from "node:child_process";
import { copyFileSync, mkdirSync, readdirSync, rmSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import * as esbuild from "esbuild";

const root = dirname(fileURLToPath(import.meta.url));
const dist = join(root, "dist");
const testOut = join(root, "node_modules", ".cache", "ev3slam-tests");
// What the backend's /docs page loads (backend/service/app.py), copied so that it needs no CDN.
const swaggerUi = join(root, "node_modules", "swagger-ui-dist");
const docsAssets = [
  "swagger-ui-bundle.js",
  "swagger-ui-bundle.js.LICENSE.txt",
  "swagger-ui.css",
  "favicon-32x32.png",
  "LICENSE",
  "NOTICE",
];

async function buildApp() {
  rmSync(dist, { recursive: true, force: true });
  mkdirSync(dist, { recursive: true });
  await esbuild.build({
    absWorkingDir: root,
    entryPoints: { main: "src/main.ts", style: "src/style.css" },
    outdir: dist,
    bundle: true,
    format: "esm",
    platform: "browser",
    target: "es2022",
    minify: true,
    sourcemap: true,
    logLevel: "warning",
  });
  copyFileSync(join(root, "index.html"), join(dist, "index.html"));
  mkdirSync(join(dist, "docs-assets"));
  for (const name of docsAssets) {
    copyFileSync(join(swaggerUi, name), join(dist, "docs-assets", name));
  }
  console.log(`built ${dist}: ${readdirSync(dist).sort().join(", ")}`);
}

function findTests(dir) {
  return readdirSync(dir, { recursive: true })
    .filter((name) => name.endsWith(".test.ts"))
    .sort()
    .map((name) => join(dir, name));
}

async function runTests() {
  const tests = findTests(join(root, "test"));
  if (tests.length === 0) {
    console.error("no test/**/*.test.ts files found");
    return 1;
  }
  rmSync(testOut, { recursive: true, force: true });
  await esbuild.build({
    absWorkingDir: root,
    entryPoints: tests,
    outdir: testOut,
    outbase: join(root, "test"),
    outExtension: { ".js": ".mjs" },
    bundle: true,
    format: "esm",
    platform: "node",
    target: "node20",
    sourcemap: "inline",
    logLevel: "warning",
  });
  const bundles = tests.map((t) =>
    join(testOut, t.slice(join(root, "test").length + 1).replace(/\.ts$/, ".mjs")),
  );
  const run = spawnSync(process.execPath, ["--enable-source-maps", "--test", "--test-reporter=spec", ...bundles], {
    stdio: "inherit",
  });
  return run.status ?? 1;
}

const mode = process.argv[2] ?? "build";
if (mode === "build") {
  await buildApp();
} else if (mode === "test") {
  process.exitCode = await runTests();
} else {
  console.error(`usage: node build.mjs [build|test], not ${JSON.stringify(mode)}`);
  process.exitCode = 2;
}
