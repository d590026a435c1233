// The validators' command line and exit, written once:
//   node SCRIPT INPUT [--config-cpp server/config.cpp]
// INPUT "-" reads stdin. Exit 0 when valid (a summary on stdout), 1 with
// every problem on stderr, 2 for a usage error.
"use strict";
const path = require("path");

function commandLine(script, inputName) {
  const usage = `usage: node ${script} ${inputName} [--config-cpp server/config.cpp]`;
  const argv = process.argv.slice(2);
  let input = null;
  let configCpp = path.join(__dirname, "..", "..", "..", "server", "config.cpp");
  for (let i = 0; i < argv.length; i++) {
    if (argv[i] === "--config-cpp" && i + 1 < argv.length) configCpp = argv[++i];
    else if (argv[i] === "-h" || argv[i] === "--help") {
      console.log(usage);
      process.exit(0);
    } else if (input === null && argv[i] !== "--config-cpp") input = argv[i];
    else {
      console.error(`${script}: unexpected argument '${argv[i]}'`);
      process.exit(2);
    }
  }
  if (input === null) {
    console.error(usage);
    process.exit(2);
  }
  return { input, configCpp };
}

// Prints the problems and exits 1, or prints `valid` and returns.
function finish(input, problems, valid) {
  if (problems.length) {
    for (const p of problems) console.error(`invalid: ${p}`);
    console.error(`${problems.length} problem(s) in ${input}`);
    process.exit(1);
  }
  console.log(valid);
}

module.exports = { commandLine, finish };
