// Prints {name: JSON schema} of the @foxglove/schemas package for the names given:
//   node dump_schemas.cjs foxglove.SceneUpdate foxglove.Log ...
"use strict";
const schemas = require("@foxglove/schemas/jsonschema");
const out = {};
for (const name of process.argv.slice(2)) {
  const key = name.replace(/^foxglove\./, "");
  if (!(key in schemas)) throw new Error(`no schema ${name} in @foxglove/schemas`);
  out[name] = schemas[key];
}
process.stdout.write(JSON.stringify(out));
