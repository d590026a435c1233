// granflow-server's settings as the validators check them: the variable
// names the server knows (read from server/config.cpp, so a new setting needs
// no change here) and the values it accepts (as config.cpp parses them).
"use strict";
const fs = require("fs");

function knownVariables(configCpp) {
  const src = fs.readFileSync(configCpp, "utf8");
  const vars = new Set([...src.matchAll(/"(GRANFLOW_[A-Z0-9_]+)"/g)].map((m) => m[1]));
  if (vars.size === 0) throw new Error(`no GRANFLOW_* settings found in ${configCpp}`);
  return vars;
}

const intAtLeast1 = (v) => /^[0-9]+$/.test(v) && Number(v) >= 1;
const positive = (v) => /^[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?$/.test(v) && Number(v) > 0;
const valueRules = {
  GRANFLOW_MAX_CONCURRENT: intAtLeast1,
  GRANFLOW_THREADS_PER_JOB: intAtLeast1,
  GRANFLOW_MAX_QUEUED: intAtLeast1,
  GRANFLOW_MAX_GRAINS: intAtLeast1,
  GRANFLOW_MAX_STEPS: intAtLeast1,
  GRANFLOW_MAX_OUTPUT_BYTES: intAtLeast1,
  GRANFLOW_CHECKPOINT_INTERVAL: positive,
  GRANFLOW_SHUTDOWN_DEADLINE: positive,
  GRANFLOW_LOG_LEVEL: (v) => ["trace", "debug", "info", "warn", "error", "critical", "off"].includes(v),
  GRANFLOW_LISTEN: (v) => /^.+:[0-9]+$/.test(v),
  GRANFLOW_HEALTH_LISTEN: (v) => /^.+:[0-9]+$/.test(v),
  GRANFLOW_INSECURE: (v) => ["0", "1", "true", "false", "yes", "no"].includes(v),
};

const loopback = (listen) => /^(127\.|localhost|\[::1\]|unix:)/.test(listen);
const on = (v) => v !== undefined && ["1", "true", "yes"].includes(v);

// The server refuses to listen beyond loopback without TLS and authentication
// unless GRANFLOW_INSECURE says so (server/config.cpp, serving_policy_error):
// the problems that would stop it, or that leave it open.
function checkIdentity(env) {
  const out = [];
  const listen = env.GRANFLOW_LISTEN ?? "127.0.0.1:50051";
  const tls = env.GRANFLOW_TLS_CERT !== undefined && env.GRANFLOW_TLS_KEY !== undefined;
  if ((env.GRANFLOW_TLS_CERT === undefined) !== (env.GRANFLOW_TLS_KEY === undefined))
    out.push(["GRANFLOW_TLS_CERT", "GRANFLOW_TLS_CERT and GRANFLOW_TLS_KEY go together"]);
  const auth = env.GRANFLOW_TOKEN_FILE !== undefined || env.GRANFLOW_TLS_CLIENT_CA !== undefined;
  if (!loopback(listen) && !(tls && auth)) {
    if (on(env.GRANFLOW_INSECURE))
      out.push(["GRANFLOW_INSECURE", "serves other machines without TLS or authentication: anyone reaching the port acts on every job"]);
    else
      out.push(["GRANFLOW_LISTEN", `${listen} reaches other machines: the server refuses to start without TLS (GRANFLOW_TLS_CERT, GRANFLOW_TLS_KEY) and authentication (GRANFLOW_TOKEN_FILE or GRANFLOW_TLS_CLIENT_CA)`]);
  }
  return out;
}

// The files the environment names that the server reads: where they must be mounted.
function secretFiles(env) {
  return ["GRANFLOW_TLS_CERT", "GRANFLOW_TLS_KEY", "GRANFLOW_TLS_CLIENT_CA", "GRANFLOW_TOKEN_FILE"]
    .filter((k) => env[k] !== undefined).map((k) => [k, env[k]]);
}

// Problems with an environment (name -> string value), as messages keyed by
// the variable: [[name, message], ...].
function checkEnvironment(env, known) {
  const out = [];
  for (const [k, v] of Object.entries(env)) {
    if (!k.startsWith("GRANFLOW_")) continue;
    if (known && !known.has(k)) out.push([k, "not a setting of granflow-server (server/config.cpp)"]);
    else if (valueRules[k] && !valueRules[k](v)) out.push([k, `value '${v}' is not one the server accepts`]);
  }
  if (env.GRANFLOW_LISTEN !== undefined && /^(127\.|localhost|\[::1\])/.test(env.GRANFLOW_LISTEN))
    out.push(["GRANFLOW_LISTEN", "loopback only: nothing outside the container (probes, published ports) reaches it"]);
  return out;
}

module.exports = { knownVariables, valueRules, checkEnvironment, checkIdentity, secretFiles };
