"""The first process of a private world (derive/headless/world.py starts it under ``unshare``, in
fresh PID, IPC, mount and network namespaces): it makes the world's file system, then becomes
the command.

    inside.py SPEC COMMAND [ARG ...]

SPEC (JSON text): {"share": [folders seen inside at their own paths], "modules": [.so files added to the
module folder], "system_modules": LinuxCNC's module folder, "nobody": the uid rtapi_app runs as
when we are root, "network": true when the network namespace is new}.

* /tmp and /dev/shm: empty tmpfs of their own (LinuxCNC's /tmp/linuxcnc.lock, its logs and
  rtapi_app's socket are the world's); each shared folder is bound back at its own path (opened
  before the tmpfs hides it), so the caller's files are read and written where they are;
* LinuxCNC's module folder: a copy in the private /tmp with the extra modules added, bound over
  the system's folder (the only folder rtapi_app loads from): the system's folder is not written;
* the loopback interface up in the new network namespace (emcsvr's NML port, TCP 5005, is then
  the world's);
* HOME a folder of the private /tmp (LinuxCNC writes its logs there when a run fails);
* as root, rtapi_app's fallback uid (RTAPI_UID) and a socket folder that uid may write.

Nothing here outlives the world: the mounts belong to its mount namespace and go with it.
Only the standard library (it runs before anything else, under any python3).
"""
import json
import os
import shutil
import subprocess
import sys


def _mount(*args: str, fds: tuple[int, ...] = ()) -> None:
    res = subprocess.run(["mount", *args], capture_output=True, text=True, pass_fds=fds)
    if res.returncode != 0:
        raise SystemExit(f"derive.headless: mount {' '.join(args)} failed: {res.stderr.strip()}")


def main() -> None:
    spec = json.loads(sys.argv[1])
    command = sys.argv[2:]
    # read before the tmpfs may hide them
    shared = [(path, os.open(path, os.O_RDONLY | os.O_DIRECTORY)) for path in spec["share"]]
    extra = {os.path.basename(so): open(so, "rb").read() for so in spec["modules"]}
    _mount("-t", "tmpfs", "-o", "mode=1777", "derive-world", "/tmp")
    _mount("-t", "tmpfs", "-o", "mode=1777", "derive-world", "/dev/shm")
    for path, fd in shared:
        os.makedirs(path, exist_ok=True)
        _mount("--no-canonicalize", "--bind", f"/proc/self/fd/{fd}", path, fds=(fd,))
        os.close(fd)
    modules = "/tmp/.derive-modules"
    shutil.copytree(spec["system_modules"], modules, symlinks=True)
    for name, data in extra.items():
        with open(os.path.join(modules, name), "wb") as fh:
            fh.write(data)
    _mount("--bind", modules, spec["system_modules"])
    if spec["network"] and shutil.which("ip"):
        subprocess.run(["ip", "link", "set", "lo", "up"], capture_output=True)
    env = dict(os.environ)
    # LinuxCNC copies its logs to $HOME/linuxcnc_*.txt when a run fails: the world's own home
    env["HOME"] = "/tmp/.derive-home"
    os.mkdir(env["HOME"], 0o700)
    if os.geteuid() == 0:
        fifo = "/tmp/.derive-rtapi"
        os.mkdir(fifo, 0o700)
        os.chown(fifo, spec["nobody"], -1)
        env.update(RTAPI_UID=str(spec["nobody"]), RTAPI_FIFO_PATH=f"{fifo}/rtapi_fifo")
    os.execvpe(command[0], command, env)


if __name__ == "__main__":
    main()
