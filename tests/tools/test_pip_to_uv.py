"""tools/pip_to_uv.py: pip's configuration → the uv flags that read the same packages."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("pip_to_uv", ROOT / "tools" / "pip_to_uv.py")
pip_to_uv = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pip_to_uv)


def test_precedence_env_over_install_over_global():
    text = ("global.find-links='/g'\n"
            "install.find-links='/i'\n"
            "global.index-url='https://mirror/simple'\n"
            ":env:.find-links='/e'\n"
            "global.extra-index-url='file:///a/simple file:///b/simple'\n")
    opts = pip_to_uv.parse_config_list(text)
    assert opts["find-links"] == "/e"
    assert opts["index-url"] == "https://mirror/simple"
    flags = pip_to_uv.uv_flags(opts)
    assert flags[:2] == ["--index-url", "https://mirror/simple"]
    assert flags[2:6] == ["--extra-index-url", "file:///a/simple", "--extra-index-url", "file:///b/simple"]
    assert flags[6:8] == ["--find-links", "/e"]
    assert flags[-2:] == ["--index-strategy", "unsafe-best-match"]  # pip's: best version anywhere


def test_order_of_lines_does_not_matter():
    a = pip_to_uv.parse_config_list(":env:.find-links='/e'\nglobal.find-links='/g'\n")
    assert a["find-links"] == "/e"


def test_constraints_cert_and_no_index():
    opts = pip_to_uv.parse_config_list("global.constraint='/etc/c.txt'\nglobal.cert='/etc/ca.crt'\n"
                                       "global.no-index='true'\n")
    flags = pip_to_uv.uv_flags(opts)
    assert flags == ["--constraint", "/etc/c.txt", "--no-index", "--native-tls"]


def test_no_configuration_no_flags():
    assert pip_to_uv.uv_flags(pip_to_uv.parse_config_list("")) == []
    # what does not change where packages come from is not translated
    assert pip_to_uv.uv_flags(pip_to_uv.parse_config_list("global.timeout='60'\nglobal.user='x'\n")) == []


def test_reads_the_real_pip_configuration(tmp_path):
    """The script against a real pip with a config file and a PIP_* variable of its own."""
    conf = tmp_path / "pip.conf"
    conf.write_text("[global]\nfind-links = /from/file\nextra-index-url = file:///x/simple\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    env.update(PIP_CONFIG_FILE=str(conf), PIP_FIND_LINKS="/from/env")
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "pip_to_uv.py")], env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    assert out[out.index("--find-links") + 1] == "/from/env"
    assert out.count("--find-links") == 1
    assert out[out.index("--extra-index-url") + 1] == "file:///x/simple"
    assert "unsafe-best-match" in out
