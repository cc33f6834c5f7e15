#!/usr/bin/env python3
"""Checks the deploy/ manifests (docs/farm.md) against each other and against the daemon.

  check_deploy.py --server BUILD/server/radbake-server --root SOURCE_DIR [--systemd-analyze PATH]

- deploy/systemd/*.service: `systemd-analyze verify` on a copy whose ExecStart runs the given
  binary (verify checks that the binary exists), plus the sandboxing and stop settings the farm
  relies on; the example /etc/default/radbake.
- deploy/k8s/*.yaml: parsed; the Deployment's GPU limit, probes, args, token Secret; the Service;
  NATS with JetStream on a claimed volume; the KEDA ScaledObject's target, stream and consumer.
- deploy/container/: Debian 12 and Mesa's Vulkan drivers, the build with the release preset, a
  non-root runtime, the NVIDIA variant's capabilities.
- Every radbake-server flag the unit, the example defaults, the container and the Deployment pass
  must be one that `radbake-server serve --help` prints.

Prints one line per check passed ("ok ..."), one per failure ("FAIL FILE: FIELD: ..."), and exits
1 on any failure; 77 (ctest's skip) when all passed but systemd-analyze was absent or cannot
verify even a minimal unit here; else 0. Needs PyYAML (Debian's python3-yaml).
"""

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile

try:
    import yaml
except ImportError:
    print("FAIL check_deploy.py: PyYAML is missing: install python3-yaml (deploy/setup-debian.sh does)")
    sys.exit(1)

SKIP = 77
INSTALLED_SERVER = "/usr/local/bin/radbake-server"
# The name a template unit is verified under (an instance needs a name: a port).
TEMPLATE_INSTANCE = "8765"


class Report:
    def __init__(self, root):
        self.root = root
        self.failures = 0
        self.passed = 0
        self.skipped = []

    def rel(self, path):
        return os.path.relpath(path, self.root)

    def ok(self, path, what):
        self.passed += 1
        print(f"ok   {self.rel(path)}: {what}")

    def fail(self, path, field, what):
        self.failures += 1
        print(f"FAIL {self.rel(path)}: {field}: {what}")

    def check(self, condition, path, field, what, why):
        """ok with `what` when condition holds, else FAIL naming the field and `why`."""
        if condition:
            self.ok(path, what)
        else:
            self.fail(path, field, why)
        return bool(condition)

    def skip(self, path, what):
        self.skipped.append(what)
        print(f"SKIP {self.rel(path)}: {what}")


# --- radbake-server serve --help -------------------------------------------------------------

def server_flags(server):
    """The long options `serve --help` lists (CLI11: "  -h,--help ...", "  --listen TEXT=...")."""
    result = subprocess.run([server, "serve", "--help"], capture_output=True, text=True, timeout=120)
    if result.returncode != 0:
        raise RuntimeError(f"`{server} serve --help` exited {result.returncode}: {result.stderr.strip()}")
    flags = set()
    for line in result.stdout.splitlines():
        match = re.match(r"^ {1,4}((?:-\w,)?--[\w][\w-]*(?:,--[\w][\w-]*)*)", line)
        if match:
            flags.update(f for f in re.findall(r"--[\w][\w-]*", match.group(1)))
    if "--listen" not in flags:
        raise RuntimeError(f"`{server} serve --help` lists no --listen: not the daemon's help?\n{result.stdout}")
    return flags


def flags_in(argv):
    """The long flags of an argument list ("--name" or "--name=value")."""
    return [a.split("=", 1)[0] for a in argv if a.startswith("--") and len(a) > 2]


def check_flags(report, path, field, argv, known):
    used = flags_in(argv)
    unknown = sorted(set(f for f in used if f not in known))
    report.check(not unknown and used, path, field,
                 f"{field}: every flag is one `radbake-server serve --help` prints ({', '.join(sorted(set(used)))})",
                 f"{', '.join(unknown) or 'no flags at all'}: not among the flags `radbake-server serve --help` prints"
                 if used else "no radbake-server flags found")


# --- systemd ---------------------------------------------------------------------------------

def parse_unit(path):
    """{section: [(key, value, line number)]}, continuation lines joined, comments dropped."""
    sections, section, pending, start = {}, None, "", 0
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, 1):
            line = raw.rstrip("\n")
            if not pending and (not line.strip() or line.lstrip().startswith(("#", ";"))):
                continue
            if pending and line.lstrip().startswith(("#", ";")):
                continue  # systemd skips comment lines inside a continuation too
            if not pending:
                start = number
            if line.endswith("\\"):
                pending += line[:-1] + " "
                continue
            line, pending = pending + line, ""
            stripped = line.strip()
            if stripped.startswith("[") and stripped.endswith("]"):
                section = stripped[1:-1]
                sections.setdefault(section, [])
            elif "=" in stripped and section is not None:
                key, value = stripped.split("=", 1)
                sections[section].append((key.strip(), value.strip(), start))
    return sections


def values(unit, section, key):
    return [v for k, v, _ in unit.get(section, []) if k == key]


def last(unit, section, key, default=None):
    found = values(unit, section, key)
    return found[-1] if found else default


def seconds(text):
    """A systemd time span ("120", "90s", "2min", "1min 30s") in seconds; None if unreadable."""
    units = {"": 1, "s": 1, "sec": 1, "second": 1, "seconds": 1, "m": 60, "min": 60, "minute": 60, "minutes": 60,
             "h": 3600, "hr": 3600, "hour": 3600, "hours": 3600, "ms": 0.001, "msec": 0.001}
    total = 0.0
    parts = re.findall(r"(\d+(?:\.\d+)?)\s*([a-z]*)", text or "")
    if not parts:
        return None
    for number, unit in parts:
        if unit not in units:
            return None
        total += float(number) * units[unit]
    return total


def run_verify(analyze, unit_dir, argument, unit_name):
    """(ok, lines naming the unit, other lines, rc) of systemd-analyze verify on one unit."""
    result = subprocess.run([analyze, "verify", "--recursive-errors=no", "--man=no", argument],
                            cwd=unit_dir, capture_output=True, text=True, timeout=120)
    lines = [l for l in (result.stdout + result.stderr).splitlines() if l.strip()]
    stem = unit_name.rsplit(".", 1)[0]
    naming = [l for l in lines if unit_name in l or stem + "." in l or stem + ":" in l]
    others = [l for l in lines if l not in naming]
    return result.returncode == 0 and not naming, naming, others, result.returncode


def verify_usable(analyze, server, workdir):
    """Whether systemd-analyze verify passes a minimal, valid unit here (else it cannot judge ours)."""
    name = "radbake-verify-control.service"
    with open(os.path.join(workdir, name), "w", encoding="utf-8") as f:
        f.write(f"[Unit]\nDescription=control\n\n[Service]\nType=exec\nExecStart={server} serve --help\n")
    ok, naming, others, rc = run_verify(analyze, workdir, "./" + name, name)
    output = "; ".join(naming + others) or "no output"
    return ok, f"{analyze} rejects even a minimal valid unit here (exit status {rc}: {output})"


def check_units(report, root, server, analyze, known):
    unit_dir = os.path.join(root, "deploy", "systemd")
    units = sorted(f for f in os.listdir(unit_dir) if f.endswith(".service")) if os.path.isdir(unit_dir) else []
    if not report.check(units, unit_dir, "*.service", "systemd units found", "no .service file in deploy/systemd"):
        return
    referenced = set()
    workdir = tempfile.mkdtemp(prefix="radbake-units-")
    try:
        usable, why = (False, "systemd-analyze not found") if not analyze else verify_usable(analyze, server, workdir)
        for name in units:
            path = os.path.join(unit_dir, name)
            unit = parse_unit(path)
            referenced |= check_unit(report, path, name, unit, known)
            if not usable:
                report.skip(path, f"systemd-analyze verify not run: {why}")
                continue
            verify_unit(report, path, name, server, analyze, workdir)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    check_defaults(report, os.path.join(unit_dir, "radbake.default"), referenced, known)


def verify_unit(report, path, name, server, analyze, workdir):
    if any(c.isspace() for c in server):
        report.fail(path, "ExecStart", f"cannot verify with a server path holding spaces: {server!r}")
        return
    with open(path, encoding="utf-8") as f:
        text = f.read()
    copy, count = re.subn(r"^ExecStart=(\S+)", lambda m: "ExecStart=" + server, text, flags=re.M)
    if count != 1:
        report.fail(path, "ExecStart", f"{count} ExecStart= lines: expected one")
        return
    with open(os.path.join(workdir, name), "w", encoding="utf-8") as f:
        f.write(copy)
    if name.endswith("@.service"):
        instance = name.replace("@.service", f"@{TEMPLATE_INSTANCE}.service")
        argument, shown = f"./{name}:{instance}", instance
    else:
        argument, shown = "./" + name, name
    ok, naming, others, rc = run_verify(analyze, workdir, argument, name if shown == name else shown)
    for line in others:
        print(f"     (systemd-analyze, not about {shown}: {line})")
    report.check(ok, path, "systemd-analyze verify",
                 f"systemd-analyze verify {shown} (ExecStart={server}): no error, no warning",
                 f"systemd-analyze verify {shown} exited {rc}:\n       " + "\n       ".join(naming or others or ["(no output)"]))


def check_unit(report, path, name, unit, known):
    """The unit's own settings; returns the environment variables its command line uses."""
    service = "Service"
    if not report.check(service in unit, path, "[Service]", "has a [Service] section", "no [Service] section"):
        return set()
    exec_start = values(unit, service, "ExecStart")
    if not report.check(len(exec_start) == 1, path, "ExecStart", "one ExecStart=", f"{len(exec_start)} ExecStart= lines"):
        return set()
    argv = shlex.split(exec_start[0])
    report.check(argv[:2] == [INSTALLED_SERVER, "serve"], path, "ExecStart",
                 f"ExecStart runs {INSTALLED_SERVER} serve",
                 f"runs {' '.join(argv[:2])!r}, not {INSTALLED_SERVER} serve (where `cmake --install` puts it)")
    check_flags(report, path, "ExecStart", argv[2:], known)
    used_vars = set(re.findall(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)\}?", exec_start[0]))
    own = {"CREDENTIALS_DIRECTORY", "STATE_DIRECTORY", "CACHE_DIRECTORY", "RUNTIME_DIRECTORY", "MAINPID"}
    defaults = {v.split("=", 1)[0] for e in values(unit, service, "Environment") for v in shlex.split(e)}
    missing = sorted(used_vars - defaults - own)
    report.check(not missing, path, "Environment",
                 f"every variable ExecStart uses has a default in Environment= ({', '.join(sorted(used_vars - own))})",
                 f"{', '.join(missing)}: used by ExecStart with no Environment= default (unset, ${{X}} is an empty argument)")

    def setting(key, want, why):
        got = last(unit, service, key)
        report.check(got == want, path, key, f"{key}={want}", f"is {got!r}, want {want!r}: {why}")

    setting("DynamicUser", "yes", "the daemon runs as a user of its own")
    setting("ProtectSystem", "strict", "everything read-only but its own directories")
    setting("ProtectHome", "yes", "no user's files")
    setting("PrivateTmp", "yes", "a /tmp of its own")
    setting("NoNewPrivileges", "yes", "nothing it runs gains privileges")
    setting("Restart", "on-failure", "a crash restarts it, a drain (exit 0) does not")
    report.check(last(unit, service, "KillSignal", "SIGTERM") in ("SIGTERM", "TERM", "15"), path, "KillSignal",
                 "KillSignal is SIGTERM (the daemon drains on it)",
                 f"is {last(unit, service, 'KillSignal')!r}: the daemon drains on SIGTERM")
    stop = seconds(last(unit, service, "TimeoutStopSec"))
    report.check(stop is not None and stop >= 60, path, "TimeoutStopSec", f"TimeoutStopSec {stop:g} s leaves a drain time"
                 if stop else "TimeoutStopSec", f"is {last(unit, service, 'TimeoutStopSec')!r}: a drain needs 60 s or more")
    report.check(last(unit, service, "PrivateDevices", "no") in ("no", "false", "0", "off"), path, "PrivateDevices",
                 "PrivateDevices off (it would hide /dev/dri and /dev/nvidia*)",
                 "is on: it hides /dev/dri and /dev/nvidia*, so Vulkan finds no GPU")
    allowed = " ".join(values(unit, service, "DeviceAllow"))
    report.check("char-drm" in allowed and "char-nvidia" in allowed, path, "DeviceAllow",
                 "DeviceAllow lets Vulkan reach /dev/dri (char-drm) and /dev/nvidia* (char-nvidia*)",
                 f"is {allowed!r}: needs char-drm and char-nvidia*")
    families = " ".join(values(unit, service, "RestrictAddressFamilies")).split()
    report.check({"AF_INET", "AF_INET6", "AF_UNIX"} <= set(families), path, "RestrictAddressFamilies",
                 f"RestrictAddressFamilies={' '.join(families)}", f"is {families}: needs AF_INET AF_INET6 AF_UNIX")
    state = last(unit, service, "StateDirectory")
    data = argv[argv.index("--data-dir") + 1] if "--data-dir" in argv[:-1] else None
    report.check(state and data == f"%S/{state}", path, "StateDirectory",
                 f"--data-dir is the StateDirectory ({data})",
                 f"--data-dir is {data!r} and StateDirectory {state!r}: the data must be in %S/<StateDirectory>")
    credentials = {v.split(":", 1)[0] for v in values(unit, service, "LoadCredential")}
    wanted = set(re.findall(r"(?:%d|\$\{?CREDENTIALS_DIRECTORY\}?)/([\w.@-]+)", exec_start[0]))
    report.check(wanted and wanted <= credentials, path, "LoadCredential",
                 f"every credential ExecStart reads is loaded ({', '.join(sorted(wanted))})",
                 f"ExecStart reads {sorted(wanted)} from the credentials directory, LoadCredential= gives {sorted(credentials)}")
    environment_files = values(unit, service, "EnvironmentFile")
    report.check("-/etc/default/radbake" in environment_files, path, "EnvironmentFile",
                 "EnvironmentFile=-/etc/default/radbake", f"is {environment_files}: want -/etc/default/radbake")
    return used_vars - own


def check_defaults(report, path, referenced, known):
    """The example /etc/default/radbake: what it sets is used by a unit, its flags are the daemon's."""
    if not report.check(os.path.isfile(path), path, "file", "example /etc/default/radbake present", "missing"):
        return
    assigned = {}
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            if "=" not in line:
                report.fail(path, f"line {number}", f"not NAME=VALUE: {line!r}")
                continue
            key, value = line.split("=", 1)
            assigned[key.strip()] = " ".join(shlex.split(value))
    unused = sorted(set(assigned) - referenced)
    report.check(not unused, path, "variables", f"every variable is one a unit reads ({', '.join(sorted(assigned))})",
                 f"{', '.join(unused)}: no unit in deploy/systemd reads it")
    for key, value in assigned.items():
        if key.endswith("_ARGS") and value:
            check_flags(report, path, key, shlex.split(value), known)


# --- Kubernetes --------------------------------------------------------------------------------

def load_k8s(report, root):
    k8s_dir = os.path.join(root, "deploy", "k8s")
    files = sorted(f for f in os.listdir(k8s_dir) if f.endswith((".yaml", ".yml"))) if os.path.isdir(k8s_dir) else []
    report.check(files, k8s_dir, "*.yaml", f"Kubernetes manifests found ({', '.join(files)})", "no .yaml in deploy/k8s")
    documents = []
    for name in files:
        path = os.path.join(k8s_dir, name)
        try:
            with open(path, encoding="utf-8") as f:
                docs = [d for d in yaml.safe_load_all(f) if d is not None]
        except yaml.YAMLError as e:
            report.fail(path, "YAML", str(e))
            continue
        bad = [i for i, d in enumerate(docs) if not (isinstance(d, dict) and d.get("apiVersion") and d.get("kind")
                                                    and (d["kind"] == "Kustomization" or (d.get("metadata") or {}).get("name")))]
        report.check(docs and not bad, path, "apiVersion/kind/metadata.name",
                     f"parses: {', '.join(d['kind'] + '/' + (d.get('metadata') or {}).get('name', '') for d in docs)}",
                     f"documents {bad} lack apiVersion, kind or metadata.name" if docs else "no documents")
        documents += [(path, d) for d in docs if isinstance(d, dict)]
    return k8s_dir, documents


def of_kind(documents, kind):
    return [(p, d) for p, d in documents if d.get("kind") == kind]


def dig(node, *keys):
    for key in keys:
        if isinstance(key, int):
            node = node[key] if isinstance(node, list) and len(node) > key else None
        else:
            node = node.get(key) if isinstance(node, dict) else None
        if node is None:
            return None
    return node


def arg_value(args, flag):
    for i, a in enumerate(args):
        if a == flag and i + 1 < len(args):
            return str(args[i + 1])
        if a.startswith(flag + "="):
            return a.split("=", 1)[1]
    return None


def port_matches(probe_port, container):
    ports = container.get("ports") or []
    return any(probe_port in (p.get("containerPort"), p.get("name")) for p in ports)


def check_k8s(report, root, known):
    k8s_dir, documents = load_k8s(report, root)
    namespaces = {(d.get("metadata") or {}).get("namespace") for _, d in documents if d.get("kind") not in ("Namespace", "Kustomization")}
    kustomizations = of_kind(documents, "Kustomization")
    for path, k in kustomizations:
        resources = k.get("resources") or []
        missing = [r for r in resources if not os.path.exists(os.path.join(os.path.dirname(path), r))]
        report.check(resources and not missing, path, "resources", f"resources exist ({', '.join(resources)})",
                     f"{missing or 'none listed'}: not files in deploy/k8s")
        namespaces.add(k.get("namespace"))
    report.check(len(namespaces) == 1 and None not in namespaces, k8s_dir, "metadata.namespace",
                 f"one namespace for every resource ({', '.join(str(n) for n in namespaces)})",
                 f"namespaces {sorted(str(n) for n in namespaces)}: the KEDA endpoint and the Services' names need one")
    namespace = next(iter(namespaces)) if len(namespaces) == 1 else None
    services = of_kind(documents, "Service")

    deployments = of_kind(documents, "Deployment")
    if not report.check(len(deployments) == 1, k8s_dir, "Deployment", "one Deployment",
                        f"{len(deployments)} Deployments: expected the daemons' one"):
        return
    path, deployment = deployments[0]
    name = deployment["metadata"]["name"]
    where = f"Deployment/{name}"
    pod = dig(deployment, "spec", "template", "spec") or {}
    containers = pod.get("containers") or []
    server = [c for c in containers if c.get("args") and "--listen" in [str(a) for a in c["args"]]] or containers[:1]
    if not report.check(server, path, f"{where} spec.template.spec.containers", "has a container", "no container"):
        return
    container = server[0]
    field = f"{where} containers[{container.get('name')}]"
    gpus = dig(container, "resources", "limits", "nvidia.com/gpu")
    report.check(gpus is not None and int(gpus) >= 1, path, f"{field}.resources.limits['nvidia.com/gpu']",
                 f"{field} limits nvidia.com/gpu: {gpus}", f"is {gpus!r}: each daemon needs a GPU from the device plugin")
    for probe, want in (("readinessProbe", "/readyz"), ("livenessProbe", "/livez")):
        get = dig(container, probe, "httpGet") or {}
        report.check(get.get("path") == want and port_matches(get.get("port"), container), path,
                     f"{field}.{probe}.httpGet",
                     f"{field} {probe}: GET {want} on the container's port {get.get('port')}",
                     f"is {get or None}: want path {want} on one of the container's ports "
                     f"{[p.get('containerPort') for p in container.get('ports') or []]}")
    grace = pod.get("terminationGracePeriodSeconds")
    report.check(isinstance(grace, int) and grace >= 60, path, f"{where} terminationGracePeriodSeconds",
                 f"{where} terminationGracePeriodSeconds {grace} leaves a drain time",
                 f"is {grace!r}: SIGTERM drains, give it 60 s or more (default 30)")
    args = [str(a) for a in container.get("args") or []]
    check_flags(report, path, f"{field}.args", args, known)
    listen = arg_value(args, "--listen") or ""
    report.check(listen.rsplit(":", 1)[0] in ("0.0.0.0", "[::]", "::"), path, f"{field}.args --listen",
                 f"--listen {listen}: reachable from the Service", f"is {listen!r}: the Service cannot reach loopback")
    listen_port = listen.rsplit(":", 1)[-1]
    report.check(any(str(p.get("containerPort")) == listen_port for p in container.get("ports") or []), path,
                 f"{field}.ports", f"containerPort {listen_port} is the --listen port",
                 f"no containerPort {listen_port} (the --listen port)")

    # The token file: from a Secret volume mounted in the container.
    token = arg_value(args, "--auth-token-file")
    volumes = {v.get("name"): v for v in pod.get("volumes") or []}
    mounts = [m for m in container.get("volumeMounts") or [] if token and token.startswith(m.get("mountPath", "").rstrip("/") + "/")]
    secret = mounts and dig(volumes.get(mounts[0].get("name")) or {}, "secret", "secretName")
    report.check(secret, path, f"{field}.args --auth-token-file",
                 f"--auth-token-file {token} comes from Secret {secret}",
                 f"is {token!r}: want a file of a mounted Secret volume")
    data = arg_value(args, "--data-dir")
    data_mounts = [m for m in container.get("volumeMounts") or [] if data and m.get("mountPath", "").rstrip("/") == data.rstrip("/")]
    report.check(data_mounts and data_mounts[0].get("name") in volumes, path, f"{field}.args --data-dir",
                 f"--data-dir {data} is a volume of the pod ({data_mounts[0].get('name') if data_mounts else ''})",
                 f"is {data!r}: want the mount path of one of the pod's volumes")

    # The queue: a NATS Service of these manifests, on its client port.
    queue = arg_value(args, "--queue") or ""
    match = re.match(r"^nats://([^:/]+):(\d+)$", queue)
    nats_service = None
    if match:
        host = match.group(1).split(".")[0]
        nats_service = next((d for _, d in services if d["metadata"]["name"] == host
                             and any(str(p.get("port")) == match.group(2) for p in dig(d, "spec", "ports") or [])), None)
    report.check(nats_service, path, f"{field}.args --queue", f"--queue {queue}: a NATS Service of these manifests",
                 f"is {queue!r}: want nats://SERVICE:PORT of a Service in deploy/k8s")

    # The daemons' Service: selects the pods, forwards to the container's port.
    labels = dig(deployment, "spec", "template", "metadata", "labels") or {}
    fronts = [(p, s) for p, s in services if (dig(s, "spec", "selector") or {}) and
              all(labels.get(k) == v for k, v in dig(s, "spec", "selector").items())]
    report.check(fronts and all(port_matches(pt.get("targetPort", pt.get("port")), container)
                                for _, s in fronts for pt in dig(s, "spec", "ports") or []),
                 fronts[0][0] if fronts else path, f"Service selecting {where}",
                 f"Service/{fronts[0][1]['metadata']['name'] if fronts else ''} selects {where}'s pods, to its port",
                 "no Service selects the Deployment's pods on its container port")

    check_nats(report, k8s_dir, documents, services, nats_service)
    check_keda(report, k8s_dir, documents, name, namespace, services)


def check_nats(report, k8s_dir, documents, services, client_service):
    sets = of_kind(documents, "StatefulSet")
    nats = [(p, s) for p, s in sets if any("nats" in str(c.get("image", "")) for c in dig(s, "spec", "template", "spec", "containers") or [])]
    if not report.check(nats, k8s_dir, "StatefulSet", "a NATS StatefulSet", "no StatefulSet running a nats image"):
        return
    path, sts = nats[0]
    where = f"StatefulSet/{sts['metadata']['name']}"
    container = next(c for c in dig(sts, "spec", "template", "spec", "containers") if "nats" in str(c.get("image")))
    args = [str(a) for a in (container.get("command") or [])[1:] + (container.get("args") or [])]
    report.check("-js" in args or "--jetstream" in args, path, f"{where} containers[{container.get('name')}].args",
                 f"{where} runs with JetStream (-js)", f"args {args}: no -js / --jetstream")
    store = arg_value(args, "-sd") or arg_value(args, "--store_dir")
    claims = {dig(c, "metadata", "name") for c in dig(sts, "spec", "volumeClaimTemplates") or []}
    mount = [m for m in container.get("volumeMounts") or [] if store and
             (store.rstrip("/") + "/").startswith(m.get("mountPath", "").rstrip("/") + "/")]
    report.check(mount and mount[0].get("name") in claims, path, f"{where} -sd / volumeClaimTemplates",
                 f"{where} stores JetStream in {store} on the claimed volume {mount[0].get('name') if mount else ''}",
                 f"store dir {store!r} is not on a volume of spec.volumeClaimTemplates ({sorted(claims)})")
    monitor = arg_value(args, "-m") or arg_value(args, "--http_port")
    report.check(monitor, path, f"{where} -m", f"{where} monitoring port {monitor} (KEDA reads /jsz there)",
                 "no -m / --http_port: KEDA reads the monitoring endpoint")
    governing = dig(sts, "spec", "serviceName")
    headless = [s for _, s in services if s["metadata"]["name"] == governing and dig(s, "spec", "clusterIP") == "None"]
    report.check(headless, path, f"{where} spec.serviceName", f"{where} is governed by the headless Service {governing}",
                 f"serviceName {governing!r} is not a headless Service (clusterIP: None) of these manifests")
    report.check(client_service is not None and dig(client_service, "spec", "clusterIP") != "None", path,
                 "Service (client)", f"the daemons' --queue names the client Service {client_service['metadata']['name']}"
                 if client_service else "", "the daemons' --queue names no client (non-headless) Service")


def check_keda(report, k8s_dir, documents, deployment, namespace, services):
    objects = of_kind(documents, "ScaledObject")
    if not report.check(len(objects) == 1, k8s_dir, "ScaledObject", "one KEDA ScaledObject", f"{len(objects)} ScaledObjects"):
        return
    path, scaled = objects[0]
    where = f"ScaledObject/{scaled['metadata']['name']}"
    target = dig(scaled, "spec", "scaleTargetRef") or {}
    report.check(target.get("name") == deployment and target.get("kind", "Deployment") == "Deployment", path,
                 f"{where} spec.scaleTargetRef", f"{where} scales Deployment/{deployment}",
                 f"is {target}: want the Deployment {deployment}")
    low = dig(scaled, "spec", "minReplicaCount")
    high = dig(scaled, "spec", "maxReplicaCount")
    report.check(isinstance(low, int) and low >= 1 and isinstance(high, int) and high >= low, path,
                 f"{where} spec.minReplicaCount/maxReplicaCount", f"{where} replicas {low}..{high}",
                 f"are {low!r}..{high!r}: at least one daemon must stay (it is the API), max >= min")
    triggers = [t for t in dig(scaled, "spec", "triggers") or [] if t.get("type") == "nats-jetstream"]
    if not report.check(triggers, path, f"{where} spec.triggers", f"{where} has a nats-jetstream trigger",
                        "no trigger of type nats-jetstream"):
        return
    meta = triggers[0].get("metadata") or {}
    for key, want in (("stream", "RADBAKE_QUEUE"), ("consumer", "radbake-bakers")):
        report.check(meta.get(key) == want, path, f"{where} triggers[nats-jetstream].metadata.{key}",
                     f"{where} trigger {key} {want}", f"is {meta.get(key)!r}, want {want!r}")
    lag = meta.get("lagThreshold")
    report.check(isinstance(lag, str) and lag.isdigit() and int(lag) >= 1, path,
                 f"{where} triggers[nats-jetstream].metadata.lagThreshold", f"{where} lagThreshold {lag}",
                 f"is {lag!r}: want a whole number >= 1, as a string (KEDA's metadata are strings)")
    endpoint = str(meta.get("natsServerMonitoringEndpoint", ""))
    match = re.match(r"^([a-z0-9-]+)\.([a-z0-9-]+)\.svc\.cluster\.local:(\d+)$", endpoint)
    service = match and next((s for _, s in services if s["metadata"]["name"] == match.group(1)
                              and any(str(p.get("port")) == match.group(3) for p in dig(s, "spec", "ports") or [])), None)
    report.check(service and match.group(2) == namespace, path,
                 f"{where} triggers[nats-jetstream].metadata.natsServerMonitoringEndpoint",
                 f"{where} reads {endpoint}: a NATS Service's monitoring port in namespace {namespace}",
                 f"is {endpoint!r}: want SERVICE.{namespace}.svc.cluster.local:PORT of a Service of these manifests")


# --- Containerfiles ----------------------------------------------------------------------------

def instructions(path):
    """[(INSTRUCTION, arguments)] of a Containerfile, continuation lines joined."""
    result, pending = [], ""
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.rstrip("\n")
            if line.lstrip().startswith("#"):
                continue
            if line.endswith("\\"):
                pending += line[:-1] + " "
                continue
            line, pending = pending + line, ""
            if line.strip():
                word, _, rest = line.strip().partition(" ")
                result.append((word.upper(), rest.strip()))
    return result


def exec_form(text):
    try:
        value = json.loads(text)
        return value if isinstance(value, list) else None
    except ValueError:
        return None


def check_container(report, root, server, known):
    directory = os.path.join(root, "deploy", "container")
    path = os.path.join(directory, "Containerfile")
    if not report.check(os.path.isfile(path), path, "file", "present", "missing"):
        return
    steps = instructions(path)
    froms = [i for i, (word, _) in enumerate(steps) if word == "FROM"]
    images = [steps[i][1].split()[0] for i in froms]
    report.check(froms and all("bookworm" in image for image in images), path, "FROM",
                 f"every stage is Debian 12 ({', '.join(images)})", f"stages {images}: want debian:bookworm images")
    report.check(len(froms) >= 2, path, "FROM", "multi-stage: the runtime stage is not the build stage",
                 "one stage: the runtime image would hold the tool chain")
    build = " ".join(rest for word, rest in steps[:froms[-1]] if word == "RUN") if froms else ""
    report.check("deploy/setup-debian.sh" in build and "cmake --preset release" in build, path, "RUN (build stage)",
                 "the build stage runs deploy/setup-debian.sh and cmake --preset release",
                 "the build stage must install with deploy/setup-debian.sh and configure with cmake --preset release")
    runtime = steps[froms[-1]:] if froms else []
    installs = " ".join(rest for word, rest in runtime if word == "RUN")
    report.check(re.search(r"\bmesa-vulkan-drivers\b", installs) and re.search(r"\blibvulkan1\b", installs), path,
                 "RUN (runtime stage)", "the runtime installs libvulkan1 and mesa-vulkan-drivers (lavapipe)",
                 "the runtime stage must install libvulkan1 and mesa-vulkan-drivers")
    users = [rest for word, rest in runtime if word == "USER"]
    report.check(users and users[-1].split(":")[0] not in ("root", "0"), path, "USER",
                 f"runs as USER {users[-1] if users else ''}", f"USER {users[-1] if users else '(none)'}: want a non-root user")
    report.check(not any(word == "HEALTHCHECK" for word, _ in steps), path, "HEALTHCHECK", "no HEALTHCHECK (the probes do it)",
                 "has a HEALTHCHECK: Kubernetes' probes check /livez and /readyz")
    report.check(any(word == "EXPOSE" and "8765" in rest.split() for word, rest in runtime), path, "EXPOSE",
                 "EXPOSE 8765", "no EXPOSE 8765")
    report.check(any(word == "VOLUME" and "/var/lib/radbake" in rest for word, rest in runtime), path, "VOLUME",
                 "VOLUME /var/lib/radbake", "no VOLUME /var/lib/radbake")
    entry = [exec_form(rest) for word, rest in runtime if word == "ENTRYPOINT"]
    report.check(entry and entry[-1] and entry[-1][0].endswith("/radbake-server") and entry[-1][1:] == ["serve"], path,
                 "ENTRYPOINT", f"ENTRYPOINT {entry[-1] if entry else ''}",
                 f"is {entry[-1] if entry else None}: want [\".../radbake-server\", \"serve\"] (exec form)")
    cmd = [exec_form(rest) for word, rest in runtime if word == "CMD"]
    if cmd and cmd[-1] is not None:
        check_flags(report, path, "CMD", cmd[-1], known)
    ignore = os.path.join(directory, "Containerfile.dockerignore")
    ignored = open(ignore, encoding="utf-8").read().split() if os.path.isfile(ignore) else []
    report.check("build" in ignored, ignore, "build", "the build context leaves build/ out",
                 "missing, or does not leave build/ out (a host build tree breaks the image's configure)")

    packages = os.path.join(directory, "runtime-packages.sh")
    with open(server, "rb") as f:
        elf = f.read(4) == b"\x7fELF"
    if elf and shutil.which("dpkg-query") and shutil.which("ldd") and os.path.isfile(packages):
        result = subprocess.run(["bash", packages, server], capture_output=True, text=True, timeout=120)
        found = result.stdout.split()
        report.check(result.returncode == 0 and "libc6" in found, packages, "output",
                     f"names the packages of the server's libraries ({len(found)}: {' '.join(found)})",
                     f"exited {result.returncode}, printed {found}: {result.stderr.strip()}")
    else:
        report.check(os.path.isfile(packages), packages, "file",
                     "present (not run: " + ("no dpkg-query or ldd here)" if elf else "--server is not an ELF binary)"), "missing")

    nvidia = os.path.join(directory, "Containerfile.nvidia")
    if not report.check(os.path.isfile(nvidia), nvidia, "file", "present", "missing"):
        return
    env = {}
    for word, rest in instructions(nvidia):
        if word == "ENV":
            for item in shlex.split(rest):
                if "=" in item:
                    key, value = item.split("=", 1)
                    env[key] = value
    capabilities = set(env.get("NVIDIA_DRIVER_CAPABILITIES", "").split(","))
    report.check({"graphics", "compute", "utility"} <= capabilities or "all" in capabilities, nvidia,
                 "ENV NVIDIA_DRIVER_CAPABILITIES", f"NVIDIA_DRIVER_CAPABILITIES={env.get('NVIDIA_DRIVER_CAPABILITIES')}",
                 f"is {env.get('NVIDIA_DRIVER_CAPABILITIES')!r}: graphics carries the driver's Vulkan ICD")
    report.check("NVIDIA_VISIBLE_DEVICES" in env, nvidia, "ENV NVIDIA_VISIBLE_DEVICES",
                 f"NVIDIA_VISIBLE_DEVICES={env.get('NVIDIA_VISIBLE_DEVICES')}", "not set")
    users = [rest for word, rest in instructions(nvidia) if word == "USER"]
    report.check(users and users[-1].split(":")[0] not in ("root", "0"), nvidia, "USER",
                 f"runs as USER {users[-1] if users else ''}", "the last USER must not be root")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--server", required=True, help="the built radbake-server")
    parser.add_argument("--root", required=True, help="the source tree")
    parser.add_argument("--systemd-analyze", default=shutil.which("systemd-analyze"),
                        help="systemd-analyze (default: from PATH; absent: the units are not verified, exit 77)")
    options = parser.parse_args()
    root = os.path.abspath(options.root)
    server = os.path.abspath(options.server)
    report = Report(root)
    if not (os.path.isfile(server) and os.access(server, os.X_OK)):
        print(f"FAIL --server: {server} is not an executable file (build the target radbake-server)")
        return 1
    try:
        known = server_flags(server)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
        print(f"FAIL --server: {e}")
        return 1
    print(f"     radbake-server serve --help: {len(known)} flags")
    check_units(report, root, server, options.systemd_analyze, known)
    check_k8s(report, root, known)
    check_container(report, root, server, known)
    print(f"check_deploy: {report.passed} checks ok, {report.failures} failed" + (f", {len(report.skipped)} skipped" if report.skipped else ""))
    if report.failures:
        return 1
    return SKIP if report.skipped else 0


if __name__ == "__main__":
    sys.exit(main())
