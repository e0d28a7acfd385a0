"""The deployment (DESIGN section 2): docker-compose.yml as docker-compose resolves it, and deploy/Dockerfile.

The topology tests read `docker-compose config`, the file after docker-compose has validated it
against the compose specification and interpolated the variables, so they test what would run.
"""

import fnmatch
import os
import re
import shlex
import shutil
import subprocess
import tomllib
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "docker-compose.yml"
DOCKERFILE = REPO / "deploy" / "Dockerfile"
DOCKERIGNORE = REPO / ".dockerignore"
API_KEY = "test-key-not-the-placeholder"
GAMUT_SERVICES = ("scheduler", "worker", "api", "sweep")
GATES = {"service_healthy", "service_completed_successfully"}


def run_compose(tmp_path: Path, *args: str, api_key: str | None = API_KEY) -> subprocess.CompletedProcess[str]:
    """Run docker-compose on the repository's file, isolated from the caller's environment and any .env file."""
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.fail("docker-compose not found: apt-get install -y docker-compose (the deployment tests validate "
                    "docker-compose.yml with it)")
    env_file = tmp_path / "empty.env"
    env_file.write_text("")
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(tmp_path)}
    if api_key is not None:
        env["GAMUT_API_KEY"] = api_key
    return subprocess.run([exe, "--env-file", str(env_file), "--file", str(COMPOSE_FILE), *args],
                          env=env, capture_output=True, text=True, timeout=60, check=False)


@pytest.fixture(scope="module")
def services(tmp_path_factory: pytest.TempPathFactory) -> dict:
    r = run_compose(tmp_path_factory.mktemp("compose"), "config")
    assert r.returncode == 0, r.stderr
    return yaml.safe_load(r.stdout)["services"]


def option(command: list[str], name: str) -> str:
    """The value after `name` in an argv list."""
    assert name in command, f"{name} missing from {command}"
    return command[command.index(name) + 1]


def health_port(service: dict) -> int:
    """The port a healthcheck probes on localhost."""
    test = service["healthcheck"]["test"]
    probe = " ".join(test) if isinstance(test, list) else test
    m = re.search(r"localhost:(\d+)/health", probe)
    assert m, f"healthcheck does not probe a local /health endpoint: {probe}"
    return int(m.group(1))


def dashboard_port(command: list[str]) -> int:
    return int(option(command, "--dashboard-address").rsplit(":", 1)[1])


def one_shots(services: dict) -> set[str]:
    return {dep for s in services.values() for dep, gate in s.get("depends_on", {}).items()
            if gate.get("condition") == "service_completed_successfully"}


def object_store(services: dict) -> str:
    return urlsplit(services["api"]["environment"]["GAMUT_S3_ENDPOINT_URL"]).hostname


# -- docker-compose accepts the file -------------------------------------------------------------


def test_config_is_valid(tmp_path: Path) -> None:
    r = run_compose(tmp_path, "config", "-q")
    assert r.returncode == 0, r.stderr


def test_config_refuses_to_run_without_an_api_key(tmp_path: Path) -> None:
    r = run_compose(tmp_path, "config", "-q", api_key=None)
    assert r.returncode != 0
    assert "GAMUT_API_KEY" in r.stderr


# -- the topology --------------------------------------------------------------------------------


def test_services(services: dict) -> None:
    assert set(GAMUT_SERVICES) | {"postgres"} <= set(services)
    store = object_store(services)
    assert store in services
    assert services["sweep"]["profiles"] == ["sweep"]
    assert any(store in services[s].get("depends_on", {}) for s in one_shots(services)), "no bucket init service"
    # `docker-compose up` starts everything but the job
    assert [name for name, s in services.items() if s.get("profiles")] == ["sweep"]
    assert services["worker"]["deploy"]["replicas"] >= 2


def test_every_long_running_service_has_a_healthcheck(services: dict) -> None:
    long_running = set(services) - one_shots(services) - {"sweep"}
    assert {"scheduler", "worker", "api", "postgres", object_store(services)} <= long_running
    for name in long_running:
        check = services[name].get("healthcheck", {})
        assert check.get("test") and check["test"] != ["NONE"] and not check.get("disable"), name


def test_every_dependency_is_gated(services: dict) -> None:
    for name, s in services.items():
        for dep, gate in s.get("depends_on", {}).items():
            assert dep in services, (name, dep)
            assert gate.get("condition") in GATES, (name, dep, gate)
            if gate["condition"] == "service_healthy":
                assert "healthcheck" in services[dep], (name, dep)
            else:
                assert services[dep].get("restart") == "no", f"{dep} is a one-shot: it must not restart"


def test_start_order(services: dict) -> None:
    def gates(name: str) -> dict[str, str]:
        return {dep: gate["condition"] for dep, gate in services[name].get("depends_on", {}).items()}

    assert gates("worker")["scheduler"] == "service_healthy"
    assert gates("api")["postgres"] == "service_healthy"
    sweep = gates("sweep")
    for dep in ("scheduler", "worker", "postgres"):
        assert sweep[dep] == "service_healthy", dep
    init = [dep for dep, cond in sweep.items() if cond == "service_completed_successfully"]
    assert init and object_store(services) in services[init[0]]["depends_on"]


def test_workers_and_driver_reach_the_scheduler_where_it_listens(services: dict) -> None:
    scheduler = services["scheduler"]["command"]
    assert scheduler[:2] == ["dask", "scheduler"]
    assert option(scheduler, "--host") == "0.0.0.0"  # noqa: S104 (the scheduler serves the compose network)
    address = f"tcp://scheduler:{option(scheduler, '--port')}"

    worker = services["worker"]["command"]
    assert worker[:3] == ["dask", "worker", address]
    assert option(worker, "--nthreads") == "1"
    assert option(worker, "--nworkers") == "1"

    sweep = services["sweep"]
    assert option(sweep["command"], "--scheduler") == address
    assert sweep["environment"]["DASK_SCHEDULER_ADDRESS"] == address


def test_healthchecks_probe_the_ports_the_services_serve(services: dict) -> None:
    assert health_port(services["scheduler"]) == dashboard_port(services["scheduler"]["command"])
    assert health_port(services["worker"]) == dashboard_port(services["worker"]["command"])
    command = services["api"]["command"]
    # migrate the catalog, then serve: sh -c "python -m workers.catalog && exec uvicorn api.app:app_from_environment ..."
    assert command[:2] == ["sh", "-c"]
    migrate, _, serve = command[2].partition("&&")
    assert migrate.split() == ["python", "-m", "workers.catalog"]
    api = serve.split()
    assert api[:4] == ["exec", "uvicorn", "api.app:app_from_environment", "--factory"]
    assert int(option(api, "--workers")) >= 1
    assert health_port(services["api"]) == int(option(api, "--port"))


def test_the_catalog_is_the_postgres_service(services: dict) -> None:
    pg = services["postgres"]["environment"]
    for name in ("api", "sweep"):
        url = urlsplit(services[name]["environment"]["GAMUT_DB_URL"])
        assert url.scheme == "postgresql+psycopg", name
        assert (url.hostname, url.port or 5432) == ("postgres", 5432), name
        assert (url.username, url.password) == (pg["POSTGRES_USER"], pg["POSTGRES_PASSWORD"]), name
        assert url.path == "/" + pg["POSTGRES_DB"], name
    assert option(services["sweep"]["command"], "--db") == services["sweep"]["environment"]["GAMUT_DB_URL"]
    # the workers never touch the catalog: the driver records shard results
    assert "GAMUT_DB_URL" not in services["worker"]["environment"]


def test_the_store_is_the_object_store_service(services: dict) -> None:
    store = object_store(services)
    keys = services[store]["environment"]
    bucket_init = next(s for s in one_shots(services) if store in services[s].get("depends_on", {}))
    for name in ("worker", "api", "sweep"):
        env = services[name]["environment"]
        url = urlsplit(env["GAMUT_STORE"])
        assert url.scheme == "s3", name
        endpoint = urlsplit(env["GAMUT_S3_ENDPOINT_URL"])
        assert (endpoint.hostname, endpoint.port) == (store, 9000), name
        assert (env["AWS_ACCESS_KEY_ID"], env["AWS_SECRET_ACCESS_KEY"]) == (keys["MINIO_ROOT_USER"], keys["MINIO_ROOT_PASSWORD"])
        assert env["AWS_DEFAULT_REGION"], name
        # the bucket init creates the bucket the store lives in
        assert f"/{url.hostname}" in " ".join(services[bucket_init]["command"]), name
    assert option(services["sweep"]["command"], "--store") == services["sweep"]["environment"]["GAMUT_STORE"]


def test_the_api_runs_deployed_with_the_callers_key(services: dict) -> None:
    env = services["api"]["environment"]
    assert env["GAMUT_ENVIRONMENT"] == "deployed"
    assert env["GAMUT_API_KEY"] == API_KEY


def test_one_image_built_from_the_dockerfile(services: dict) -> None:
    images = {services[name]["image"] for name in GAMUT_SERVICES}
    assert len(images) == 1, images
    for name in GAMUT_SERVICES:
        build = services[name]["build"]
        assert Path(build["context"]) == REPO, name
        assert REPO / build["dockerfile"] == DOCKERFILE, name


# -- the image -----------------------------------------------------------------------------------


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined and comments dropped."""
    lines = [line for line in DOCKERFILE.read_text().splitlines() if not line.lstrip().startswith("#")]
    joined = re.sub(r"\\\n", " ", "\n".join(lines))
    return [(line.split(None, 1)[0].upper(), line.split(None, 1)[1]) for line in joined.splitlines() if line.strip()]


def instruction_args(name: str) -> list[str]:
    return [args for instr, args in dockerfile_instructions() if instr == name]


def in_build_context(name: str) -> bool:
    """Whether .dockerignore lets a top-level path into the build context (last matching pattern wins)."""
    included = True
    for line in DOCKERIGNORE.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#") and fnmatch.fnmatchcase(name, line.lstrip("!").strip("/")):
            included = line.startswith("!")
    return included


def test_debian_base_with_libllvm() -> None:
    (base,) = instruction_args("FROM")
    assert re.search(r"\b(bookworm|trixie|debian)\b", base), base
    installs = [args for args in instruction_args("RUN") if "apt-get install" in args]
    packages = re.findall(r"\blibllvm(\d+)\b", " ".join(installs))
    assert packages, "libllvm is not installed"
    env = dict(pair.split("=", 1) for args in instruction_args("ENV") for pair in shlex.split(args))
    lib = env["DRJIT_LIBLLVM_PATH"]
    assert lib.startswith("/usr/lib/")
    assert re.fullmatch(r"libLLVM-(\d+)\.so", Path(lib).name), lib
    assert Path(lib).name == f"libLLVM-{packages[0]}.so", "DRJIT_LIBLLVM_PATH names another LLVM than the one installed"
    assert int(packages[0]) >= 16, "Mitsuba's llvm variant needs libLLVM >= 16"


def test_the_package_is_installed_with_the_deployment_extras() -> None:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    declared = set(pyproject["project"]["optional-dependencies"])
    installs = [m for args in instruction_args("RUN") for m in re.findall(r"pip install\s+'?\.\[([^\]]+)\]", args)]
    assert installs, "the package is not pip-installed from the build context"
    for extras in installs:
        wanted = {e.strip() for e in extras.split(",")}
        assert {"workers", "server", "s3"} <= wanted
        assert wanted <= declared, f"extras not in pyproject.toml: {wanted - declared}"


def test_the_image_copies_what_pip_needs() -> None:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    copied = {src.removeprefix("./").rstrip("/") for args in instruction_args("COPY") for src in shlex.split(args)[:-1]}
    include = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = {p.name for p in REPO.iterdir()
                if (p / "__init__.py").is_file() and any(fnmatch.fnmatchcase(p.name, pat) for pat in include)}
    needed = packages | {"pyproject.toml", pyproject["project"]["readme"]}
    assert needed <= copied, needed - copied
    for name in copied:
        assert (REPO / name).exists(), name
        assert in_build_context(name), f".dockerignore keeps {name} out of the build context"
    for name in (".git", ".venv", "tests"):
        assert not in_build_context(name), name


def test_runs_as_a_non_root_user() -> None:
    users = instruction_args("USER")
    assert users, "no USER: the image would run as root"
    assert users[-1].split(":")[0] not in {"root", "0"}
