// Validates one glTF or GLB file with the Khronos glTF-Validator (the gltf-validator npm package,
// installed by .ci/run under target/npm) and prints its JSON report: `node validate.mjs FILE`.
// External buffers and images are read beside the file; a URI leaving its folder (absolute, or
// climbing out with ..) is not read, and the validator reports it as a file it could not load.
import { createRequire } from "node:module";
import { readFile } from "node:fs/promises";
import path from "node:path";

const require = createRequire(new URL("../../target/npm/package.json", import.meta.url));
const validator = require("gltf-validator");

const file = process.argv[2];
const folder = path.dirname(path.resolve(file));
const report = await validator.validateBytes(new Uint8Array(await readFile(file)), {
  uri: path.basename(file),
  maxIssues: 0,
  externalResourceFunction: async (uri) => {
    const target = path.resolve(folder, decodeURIComponent(uri));
    if (path.relative(folder, target).startsWith("..") || path.isAbsolute(decodeURIComponent(uri))) {
      throw new Error(`${uri} leaves the file's folder`);
    }
    return new Uint8Array(await readFile(target));
  },
});
console.log(JSON.stringify(report, null, 1));
