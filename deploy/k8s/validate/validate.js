#!/usr/bin/env node
// Offline checks of granflow's rendered Kubernetes manifests (the output of
// `kubectl kustomize deploy/k8s`), in three layers:
//
//  1. schema: every object against the Kubernetes API's OpenAPI schema, with
//     the validators of the npm package kubernetes-models (types, required
//     fields, enums, formats): e.g. a probe's port given as a string;
//  2. strict fields: no field the API does not know (the schema above lets
//     unknown fields through, and so would a lenient API server: a misspelt
//     `readinesProbe` would silently be no probe). The known fields are read
//     from the package's type declarations (.d.ts), one interface per type;
//  3. granflow's rules: the server container serves gRPC on 50051 (TLS, with
//     tokens: it refuses a non-loopback address otherwise) with gRPC
//     readiness and liveness probes on the plaintext health port
//     (GRANFLOW_HEALTH_LISTEN), the TLS and token files on read-only Secret
//     volumes, its data directory is a
//     persistent volume, its GRANFLOW_* variables are ones the server knows
//     (server/config.cpp) with values it accepts, the job limits fit the
//     resources, the grace period outlasts the shutdown deadline, and the
//     Services select the pod and target its port.
//
// usage: node validate.js RENDERED.yaml [--config-cpp server/config.cpp]
// Prints every problem as `KIND/NAME: path: message` and exits 1 if there is
// any, 0 with a summary otherwise; 2 for a usage error.
"use strict";

const fs = require("fs");
const path = require("path");
const YAML = require("yaml");

const { commandLine, finish } = require("./cli");

const { input, configCpp } = commandLine("validate.js", "RENDERED.yaml");

const problems = [];
const problem = (obj, where, message) => {
  const id = obj ? `${obj.kind || "?"}/${(obj.metadata && obj.metadata.name) || "?"}` : input;
  problems.push(`${id}: ${where ? where + ": " : ""}${message}`);
};

// ---------------------------------------------------------------------------
// Parse the documents.
const text = input === "-" ? fs.readFileSync(0, "utf8") : fs.readFileSync(input, "utf8");
const objects = [];
for (const doc of YAML.parseAllDocuments(text)) {
  for (const e of doc.errors) problem(null, "", `YAML: ${e.message}`);
  const o = doc.toJS();
  if (o === null || o === undefined) continue;
  if (typeof o !== "object" || Array.isArray(o)) {
    problem(null, "", "a document that is not an object");
    continue;
  }
  objects.push(o);
}
if (objects.length === 0) problem(null, "", "no objects");

// ---------------------------------------------------------------------------
// 1. Schema. apiVersion "v1" -> kubernetes-models/v1/Kind,
// "apps/v1" -> kubernetes-models/apps/v1/Kind.
const modelsRoot = path.join(__dirname, "node_modules", "kubernetes-models");
function modelFile(o) {
  if (typeof o.apiVersion !== "string" || typeof o.kind !== "string") return null;
  const rel = path.join(o.apiVersion, o.kind);
  if (!/^[A-Za-z0-9./]+$/.test(rel)) return null;
  const f = path.join(modelsRoot, rel + ".js");
  return fs.existsSync(f) ? f : null;
}
for (const o of objects) {
  const f = modelFile(o);
  if (!f) {
    problem(o, "", `unknown apiVersion/kind '${o.apiVersion}' '${o.kind}'`);
    continue;
  }
  const mod = require(f);
  const Model = mod[o.kind] || mod.default;
  try {
    new Model(o).validate();
  } catch (e) {
    const errs = (e && e.errors) || [];
    if (errs.length === 0) problem(o, "", String(e && e.message ? e.message : e));
    for (const er of errs)
      problem(o, er.instancePath || "/", `${er.message}${er.params && er.params.allowedValues ? " " + JSON.stringify(er.params.allowedValues) : ""}`);
  }
}

// ---------------------------------------------------------------------------
// 2. Strict fields, from the type declarations. Each .d.ts of the package
// declares one interface (`export interface IName { "field"?: Type; ... }`)
// and imports the interfaces its fields use from other .d.ts files.
const ifaceCache = new Map();
function resolveDts(fromFile, spec) {
  let base;
  if (spec.startsWith(".")) base = path.resolve(path.dirname(fromFile), spec);
  else {
    const parts = spec.split("/");
    const pkg = spec.startsWith("@") ? parts.slice(0, 2).join("/") : parts[0];
    const sub = parts.slice(spec.startsWith("@") ? 2 : 1).join("/");
    // The package's folder in the nearest node_modules above (its exports
    // map hides package.json from require.resolve).
    let dir = path.dirname(fromFile);
    base = null;
    for (;;) {
      const cand = path.join(dir, "node_modules", pkg);
      if (fs.existsSync(cand)) {
        base = path.join(cand, sub);
        break;
      }
      const up = path.dirname(dir);
      if (up === dir) return null;
      dir = up;
    }
  }
  for (const c of [base + ".d.ts", path.join(base, "index.d.ts")]) if (fs.existsSync(c)) return c;
  return null;
}
// The index of the brace that closes the one at `open`.
function matchingBrace(src, open) {
  let depth = 0;
  for (let j = open; j < src.length; j++) {
    if (src[j] === "{") depth++;
    else if (src[j] === "}" && --depth === 0) return j;
  }
  return src.length - 1;
}
// `{ "name"?: Type; ... }` -> Map(name -> type string); top-level members
// only, a Type may hold nested braces (inline object types).
function parseMembers(block) {
  const body = block.trim().replace(/^\{/, "").replace(/\}$/, "");
  const fields = new Map();
  let k = 0;
  while (k < body.length) {
    const fm = /\s*"([^"]+)"\??:\s*/y;
    fm.lastIndex = k;
    const r = fm.exec(body);
    if (!r) break;
    let d = 0, e = fm.lastIndex;
    for (; e < body.length; e++) {
      const c = body[e];
      if (c === "{" || c === "<" || c === "(") d++;
      else if (c === "}" || c === ">" || c === ")") d--;
      else if (c === ";" && d === 0) break;
    }
    fields.set(r[1], body.slice(fm.lastIndex, e).trim());
    k = e + 1;
  }
  return fields;
}
// -> {fields: Map(name -> type string), imports: Map(name -> file)} or null
function readIface(file) {
  if (ifaceCache.has(file)) return ifaceCache.get(file);
  const src = fs.readFileSync(file, "utf8").replace(/\/\*[\s\S]*?\*\//g, "");
  const imports = new Map();
  for (const m of src.matchAll(/import\s*\{([^}]*)\}\s*from\s*"([^"]+)"/g))
    for (const n of m[1].split(",").map((s) => s.trim()).filter(Boolean)) {
      const [orig, alias] = n.split(/\s+as\s+/);
      const f = resolveDts(file, m[2]);
      if (f) imports.set((alias || orig).trim(), f);
    }
  const m = src.match(/export interface \w+(?:<[^>]*>)?\s*(?:extends [^{]*)?\{/);
  const res = m ? { fields: parseMembers(src.slice(m.index + m[0].length - 1, matchingBrace(src, m.index + m[0].length - 1) + 1)), imports } : null;
  ifaceCache.set(file, res);
  return res;
}
// The interface a type string stands for, if it names one: `IIoK8s...`,
// `Array<IIoK8s...>` (elements), `{ [key: string]: IIoK8s... }` (values).
// An inline object type (`{ "a"?: ...; }`, `Array<{ ... }>`) stands for
// itself, with the imports of the file it is written in.
function typeTarget(t) {
  let m;
  if ((m = t.match(/^Array<\s*(\w+)\s*>$/))) return { kind: "array", name: m[1] };
  if ((m = t.match(/^Array<\s*(\{\s*"[\s\S]*\})\s*>$/))) return { kind: "array", inline: m[1] };
  if ((m = t.match(/^\{\s*\[key: string\]:\s*(\w+);?\s*\}$/))) return { kind: "map", name: m[1] };
  if ((m = t.match(/^(I\w+)$/))) return { kind: "object", name: m[1] };
  if (/^\{\s*"/.test(t)) return { kind: "object", inline: t };
  return null;
}
function strict(o, value, iface, where) {
  if (!iface || value === null || typeof value !== "object" || Array.isArray(value)) return;
  for (const [k, v] of Object.entries(value)) {
    if (!iface.fields.has(k)) {
      problem(o, `${where}/${k}`, "unknown field");
      continue;
    }
    const t = typeTarget(iface.fields.get(k));
    if (!t) continue;
    let sub;
    if (t.inline) sub = { fields: parseMembers(t.inline), imports: iface.imports };
    else if (iface.imports.has(t.name)) sub = readIface(iface.imports.get(t.name));
    else continue;
    if (t.kind === "array" && Array.isArray(v)) v.forEach((x, i) => strict(o, x, sub, `${where}/${k}/${i}`));
    else if (t.kind === "map" && v && typeof v === "object")
      for (const [mk, mv] of Object.entries(v)) strict(o, mv, sub, `${where}/${k}/${mk}`);
    else if (t.kind === "object") strict(o, v, sub, `${where}/${k}`);
  }
}
for (const o of objects) {
  const f = modelFile(o);
  if (!f) continue;
  const iface = readIface(f.replace(/\.js$/, ".d.ts"));
  if (!iface || iface.fields.size === 0) {
    problem(o, "", "no field list for this kind in kubernetes-models (cannot check fields)");
    continue;
  }
  strict(o, o, iface, "");
}

// ---------------------------------------------------------------------------
// 3. granflow's rules.
const GRPC_PORT = 50051;
const byKind = (k) => objects.filter((o) => o.kind === k);
const workloads = [...byKind("StatefulSet"), ...byKind("Deployment")].filter(
  (o) => o.metadata && o.metadata.name === "granflow-server");

// The settings the server knows, and how each must look (server/config.cpp).
const settings = require("./settings");
let knownVars = null;
try {
  knownVars = settings.knownVariables(configCpp);
} catch (e) {
  problems.push(`${configCpp}: cannot read the server's settings (${e.message})`);
}

// Kubernetes quantities: "4", "500m", "8Gi".
function cpuCores(q) {
  if (q === undefined || q === null) return null;
  const s = String(q);
  if (/^[0-9.]+m$/.test(s)) return Number(s.slice(0, -1)) / 1000;
  if (/^[0-9.]+$/.test(s)) return Number(s);
  return NaN;
}
function bytes(q) {
  if (q === undefined || q === null) return null;
  const m = String(q).match(/^([0-9.]+)(Ki|Mi|Gi|Ti|Pi|k|M|G|T|P)?$/);
  if (!m) return NaN;
  const mult = { Ki: 2 ** 10, Mi: 2 ** 20, Gi: 2 ** 30, Ti: 2 ** 40, Pi: 2 ** 50, k: 1e3, M: 1e6, G: 1e9, T: 1e12, P: 1e15 };
  return Number(m[1]) * (m[2] ? mult[m[2]] : 1);
}

if (workloads.length !== 1)
  problems.push(`granflow: expected one StatefulSet or Deployment named granflow-server, found ${workloads.length}`);
for (const w of workloads) {
  const spec = w.spec || {};
  const pod = (spec.template && spec.template.spec) || {};
  const podLabels = (spec.template && spec.template.metadata && spec.template.metadata.labels) || {};
  const containers = pod.containers || [];
  const c = containers.find((x) => x.name === "server");
  if (!c) {
    problem(w, "/spec/template/spec/containers", "no container named 'server'");
    continue;
  }
  const cw = `/spec/template/spec/containers/${containers.indexOf(c)}`;
  if ((spec.replicas ?? 1) !== 1)
    problem(w, "/spec/replicas", `must be 1 (one server owns the journal), got ${spec.replicas}`);

  // The environment: env entries and envFrom ConfigMaps of the render.
  const env = {};
  for (const ef of c.envFrom || []) {
    if (!ef.configMapRef) continue;
    const cm = byKind("ConfigMap").find((x) => x.metadata && x.metadata.name === ef.configMapRef.name);
    if (!cm) {
      if (!ef.configMapRef.optional) problem(w, `${cw}/envFrom`, `ConfigMap '${ef.configMapRef.name}' is not in the manifests`);
      continue;
    }
    Object.assign(env, Object.fromEntries(Object.entries(cm.data || {}).map(([k, v]) => [(ef.prefix || "") + k, String(v)])));
  }
  for (const e of c.env || []) if (e.value !== undefined) env[e.name] = String(e.value);
  for (const [k, msg] of settings.checkEnvironment(env, knownVars)) problem(w, `${cw}/env ${k}`, msg);
  for (const [k, msg] of settings.checkIdentity(env)) problem(w, `${cw}/env ${k}`, msg);
  // The TLS files and the token file come from Secret volumes, read-only.
  for (const [k, path] of settings.secretFiles(env)) {
    const m = (c.volumeMounts || []).find((vm) => path.startsWith(vm.mountPath.replace(/\/+$/, "") + "/"));
    const vol = m && (pod.volumes || []).find((v) => v.name === m.name);
    if (!m) problem(w, `${cw}/env ${k}`, `${path} is on no volume mount`);
    else if (!(vol && vol.secret)) problem(w, `${cw}/volumeMounts/${m.name}`, `${k}'s ${path} is not on a Secret volume`);
    else if (!m.readOnly) problem(w, `${cw}/volumeMounts/${m.name}`, "a Secret volume mounted writable");
  }
  // The kubelet's gRPC probe speaks plaintext: with TLS on the API port it
  // needs the health-only port (GRANFLOW_HEALTH_LISTEN).
  const tlsOn = env.GRANFLOW_TLS_CERT !== undefined;
  const healthPort = env.GRANFLOW_HEALTH_LISTEN !== undefined ? Number(env.GRANFLOW_HEALTH_LISTEN.split(":").pop()) : null;
  if (tlsOn && healthPort === null)
    problem(w, `${cw}/env GRANFLOW_HEALTH_LISTEN`, "unset with TLS: the kubelet's plaintext gRPC probes cannot reach the TLS port");
  if (env.GRANFLOW_HEALTH_LISTEN !== undefined && /^(127\.|localhost|\[::1\])/.test(env.GRANFLOW_HEALTH_LISTEN))
    problem(w, `${cw}/env GRANFLOW_HEALTH_LISTEN`, "loopback only: the kubelet's probes come from outside the pod");
  const PROBE_PORT = healthPort ?? GRPC_PORT;
  if (env.GRANFLOW_LISTEN !== undefined) {
    const port = Number(env.GRANFLOW_LISTEN.split(":").pop());
    if (port !== GRPC_PORT) problem(w, `${cw}/env GRANFLOW_LISTEN`, `port ${port}, but the probes and Services use ${GRPC_PORT}`);
  }

  // Service links: without enableServiceLinks: false every Service of the
  // namespace puts NAME_SERVICE_HOST, NAME_PORT, ... into the environment;
  // for the Service granflow-server those are GRANFLOW_SERVER_*: variables
  // in the server's namespace of settings that no one set.
  if (pod.enableServiceLinks !== false)
    problem(w, "/spec/template/spec/enableServiceLinks", "must be false: the Service granflow-server would inject GRANFLOW_SERVER_* variables");

  // The port.
  const ports = c.ports || [];
  const grpcPort = ports.find((p) => p.containerPort === GRPC_PORT);
  if (!grpcPort) problem(w, `${cw}/ports`, `no containerPort ${GRPC_PORT}`);

  // Probes: the kubelet's own gRPC health check, on the health port (or the
  // gRPC port when it is plaintext).
  for (const probe of ["readinessProbe", "livenessProbe"]) {
    const p = c[probe];
    if (!p) {
      problem(w, `${cw}/${probe}`, "missing");
      continue;
    }
    if (!p.grpc) problem(w, `${cw}/${probe}`, "must be a grpc probe (grpc.health.v1.Health, as `granflow health`)");
    else {
      if (p.grpc.port !== PROBE_PORT) problem(w, `${cw}/${probe}/grpc/port`, `must be ${PROBE_PORT}, got ${JSON.stringify(p.grpc.port)}`);
      if (p.grpc.service !== undefined && p.grpc.service !== "" && p.grpc.service !== "granflow.v1.Granflow")
        problem(w, `${cw}/${probe}/grpc/service`, `'${p.grpc.service}' is not a service the server reports`);
    }
  }
  if (c.startupProbe && c.startupProbe.grpc && c.startupProbe.grpc.port !== PROBE_PORT)
    problem(w, `${cw}/startupProbe/grpc/port`, `must be ${PROBE_PORT}, got ${JSON.stringify(c.startupProbe.grpc.port)}`);
  if (healthPort !== null && !ports.some((p) => p.containerPort === healthPort))
    problem(w, `${cw}/ports`, `no containerPort ${healthPort} (GRANFLOW_HEALTH_LISTEN)`);

  // Resources and the job limits.
  const res = c.resources || {};
  const req = res.requests || {};
  const lim = res.limits || {};
  for (const r of ["cpu", "memory"]) {
    if (req[r] === undefined) problem(w, `${cw}/resources/requests/${r}`, "missing");
    if (lim[r] === undefined) problem(w, `${cw}/resources/limits/${r}`, "missing");
  }
  const cpuReq = cpuCores(req.cpu), cpuLim = cpuCores(lim.cpu);
  if (Number.isNaN(cpuReq) || Number.isNaN(cpuLim)) problem(w, `${cw}/resources`, "cpu is not a quantity");
  if (bytes(req.memory) !== null && bytes(lim.memory) !== null && bytes(req.memory) > bytes(lim.memory))
    problem(w, `${cw}/resources`, "memory request above its limit");
  if (cpuReq !== null && cpuLim !== null && cpuReq > cpuLim) problem(w, `${cw}/resources`, "cpu request above its limit");
  const threads = env.GRANFLOW_THREADS_PER_JOB;
  const conc = Number(env.GRANFLOW_MAX_CONCURRENT ?? "1");
  if (threads === undefined)
    problem(w, `${cw}/env GRANFLOW_THREADS_PER_JOB`, "unset: the server would count the node's cores, not the pod's CPUs");
  else if (cpuReq !== null && !Number.isNaN(cpuReq)) {
    if (Number(threads) * conc > Math.max(1, Math.floor(cpuReq)))
      problem(w, `${cw}/env`, `GRANFLOW_MAX_CONCURRENT x GRANFLOW_THREADS_PER_JOB = ${conc} x ${threads} threads exceed the CPU request ${req.cpu}`);
    if (Number(threads) * conc < Math.floor(cpuReq))
      problem(w, `${cw}/env`, `GRANFLOW_MAX_CONCURRENT x GRANFLOW_THREADS_PER_JOB = ${conc} x ${threads} threads leave part of the CPU request ${req.cpu} idle`);
  }

  // Shutdown: the grace period outlasts the server's deadline.
  const deadline = Number(env.GRANFLOW_SHUTDOWN_DEADLINE ?? "30");
  const grace = pod.terminationGracePeriodSeconds ?? 30;
  if (!(grace > deadline))
    problem(w, "/spec/template/spec/terminationGracePeriodSeconds", `${grace} s does not outlast GRANFLOW_SHUTDOWN_DEADLINE ${deadline} s: running jobs would be killed before they checkpoint`);

  // The data directory is on a persistent volume.
  const dataDir = (env.GRANFLOW_DATA_DIR ?? "/var/lib/granflow").replace(/\/+$/, "");
  const mount = (c.volumeMounts || []).find((m) => m.mountPath.replace(/\/+$/, "") === dataDir);
  if (!mount) problem(w, `${cw}/volumeMounts`, `nothing mounted at the data directory ${dataDir}`);
  else {
    const claimNames = ((spec.volumeClaimTemplates || []).map((t) => t.metadata && t.metadata.name));
    const vol = (pod.volumes || []).find((v) => v.name === mount.name);
    const persistent = claimNames.includes(mount.name) || (vol && vol.persistentVolumeClaim);
    if (!persistent) problem(w, `${cw}/volumeMounts/${mount.name}`, `the data directory ${dataDir} is not on a persistent volume (claim)`);
    if (mount.readOnly) problem(w, `${cw}/volumeMounts/${mount.name}`, "the data directory is read-only");
  }
  if (w.kind === "Deployment" && !(spec.strategy && spec.strategy.type === "Recreate"))
    problem(w, "/spec/strategy", "a Deployment with a ReadWriteOnce journal volume needs strategy Recreate");

  // The selector selects the pod.
  const sel = (spec.selector && spec.selector.matchLabels) || {};
  for (const [k, v] of Object.entries(sel))
    if (podLabels[k] !== v) problem(w, "/spec/selector", `matchLabels ${k}=${v} is not on the pod template`);

  // Services: select this pod, target the gRPC port.
  const services = byKind("Service");
  if (services.length === 0) problems.push("granflow: no Service");
  for (const s of services) {
    const ss = s.spec || {};
    const selector = ss.selector || {};
    if (Object.keys(selector).length === 0) problem(s, "/spec/selector", "empty: selects no granflow pod");
    for (const [k, v] of Object.entries(selector))
      if (podLabels[k] !== v) problem(s, "/spec/selector", `${k}=${v} is not a label of the granflow-server pods`);
    for (const [i, p] of (ss.ports || []).entries()) {
      const t = p.targetPort ?? p.port;
      const ok = typeof t === "number" ? ports.some((cp) => cp.containerPort === t) : ports.some((cp) => cp.name === t);
      if (!ok) problem(s, `/spec/ports/${i}/targetPort`, `${JSON.stringify(t)} is no port of the server container`);
      else if ((typeof t === "number" ? t : (ports.find((cp) => cp.name === t) || {}).containerPort) !== GRPC_PORT)
        problem(s, `/spec/ports/${i}/targetPort`, `does not reach the gRPC port ${GRPC_PORT}`);
    }
  }
  if (w.kind === "StatefulSet" && !services.some((s) => s.metadata.name === spec.serviceName))
    problem(w, "/spec/serviceName", `no Service '${spec.serviceName}' in the manifests`);
}

// ---------------------------------------------------------------------------
finish(input, problems, `valid: ${objects.length} objects (${objects.map((o) => `${o.kind}/${o.metadata.name}`).join(", ")})`);
