"""Issue 14, row by row: bad input, damaged files and re-runs give a clear one-line error (exit code 2) or the right
result, and nothing shipped (data/) or tracked (results/) is overwritten by a user's command."""

import hashlib
import json
import shutil
import warnings

import numpy as np
import pytest
import torch
from conftest import REPO, assert_one_line_error, find_run, make_agent, run_script

from envs.checkpoint import CheckpointError, read_agent
from envs.cli import bad_input_exits, quote
from envs.comm import MessagesError, MessageSource, check_source
from envs.domains import DOMAINS
from envs.embeddings import array_digest, load_embeddings
from envs.manifest import DamagedFile, check, write_manifest
from envs.sbert import UnreadableMessage

SHIPPED = REPO / "data" / "agents" / "lander" / "rlzoo" / "comm_seed1.pt"
LEGACY = REPO / "data" / "agents" / "legacy" / "lander_zone_penalty1"
MINE = {
    "left": ["the left is lava"],
    "right": ["the right is lava"],
    "center": ["lava over the pad"],
    "none": ["no lava anywhere"],
}
MINE_MERGE = {"left": ["a car cuts in from the left"], "right": ["a car cuts in from the right"]}


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write(path, obj):
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    """<root>/<domain>/{none,oracle}_seed1.pt with untrained weights: the fastest agents to evaluate."""
    root = tmp_path_factory.mktemp("agents")
    for domain in ("lander", "merge"):
        (root / domain).mkdir()
        for mode in ("none", "oracle"):
            make_agent(domain, mode, 1, root / domain / f"{mode}_seed1.pt")
    return root


def table1(agents, *argv, check=True):
    return run_script(
        REPO / "table1.py",
        "--agents-dir",
        agents,
        "--conditions",
        "none",
        "oracle",
        "--episodes",
        "2",
        "--eval-actions",
        "greedy",
        "--no-plots",
        "--jobs",
        "1",
        *argv,
        check=check,
    )


# row 1: `table1.py --messages my.json` with a valid lander file evaluated every lander agent, then crashed on merge
def test_one_file_cannot_serve_two_domains_and_is_refused_before_any_evaluation(agents, tmp_path):
    mine = write(tmp_path / "mine.json", MINE)
    proc = table1(agents, "--messages", mine, "--out-dir", tmp_path / "out", check=False)
    assert_one_line_error(proc, str(mine), "--domains has lander and merge", f"lander={mine} merge=FILE")
    assert not (tmp_path / "out").exists(), "nothing was evaluated"
    # one file per domain, or one file with a section per domain: both domains hear their own phrasings
    both = write(tmp_path / "both.json", {"lander": MINE, "merge": MINE_MERGE})
    for messages in ([f"lander={mine}", f"merge={write(tmp_path / 'cars.json', MINE_MERGE)}"], [both]):
        out = tmp_path / f"out_{len(messages)}"
        table1(agents, "--messages", *messages, "--out-dir", out)
        for domain, phrasings in (("lander", MINE), ("merge", MINE_MERGE)):
            heard = json.loads((out / "evals" / f"{domain}_oracle_seed1.json").read_text())["episodes"]
            assert [e["message"] for e in heard] == [phrasings[e["intent"]][0] for e in heard]


# row 2: the same with --domains lander overwrote the tracked results/table1.{md,json} and learning_curves.png
def test_my_messages_go_to_runs_and_never_overwrite_the_tracked_table(agents, tmp_path):
    tracked = {path: sha(path) for path in (REPO / "results").glob("table1.*")}
    tracked[REPO / "results" / "learning_curves.png"] = sha(REPO / "results" / "learning_curves.png")
    mine = write(tmp_path / "mine.json", MINE)
    table1(agents, "--messages", mine, "--domains", "lander", "--runs-dir", tmp_path / "runs")
    (out,) = (tmp_path / "runs").glob("table1__*")  # named after what differs from Table 1 itself
    assert out.name.startswith("table1__mine__domains_lander__") and out.name.endswith(f"__agents_{agents.name}"), out.name
    result = json.loads((out / "table1.json").read_text())
    assert result["messages"] == str(mine) and set(result["domains"]) == {"lander"}
    assert (out / "table1.md").read_text().startswith(f"# Table 1, reproduced (messages: {mine})")
    assert {path: sha(path) for path in tracked} == tracked


def damage(path, tensor_name, n_bytes=400):
    """Overwrite ``n_bytes`` inside the stored bytes of one tensor of an agent checkpoint (found by its values)."""
    data = bytearray(path.read_bytes())
    stored = torch.load(path, weights_only=True)["model"][tensor_name].numpy().tobytes()
    start = data.find(stored)
    assert start > 0 and len(stored) > n_bytes + 100
    data[start + 100 : start + 100 + n_bytes] = bytes(b ^ 0x5A for b in data[start + 100 : start + 100 + n_bytes])
    path.write_bytes(bytes(data))


def shipped_copy(tmp_path, relative):
    """``data/<relative>`` copied into ``<tmp>/data/`` with the manifest, as in the repository."""
    copy = tmp_path / "data" / relative
    copy.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(REPO / "data" / relative, copy)
    shutil.copy(REPO / "data" / "MANIFEST.json", tmp_path / "data" / "MANIFEST.json")
    return copy


# row 3: 400 bytes overwritten in a shipped agent's actor (or critic) weights loaded and evaluated silently
@pytest.mark.parametrize("tensor", ["actor.0.weight", "critic.0.weight"])
def test_a_damaged_shipped_agent_is_refused(tmp_path, tensor):
    copy = shipped_copy(tmp_path, "agents/lander/rlzoo/comm_seed1.pt")
    read_agent(copy, "lander")  # intact, it loads
    damage(copy, tensor)
    with pytest.raises(DamagedFile, match="MANIFEST.json"):
        read_agent(copy, "lander")
    # an agent saved now carries the digest of its tensors, with or without a manifest
    fresh = tmp_path / "fresh.pt"
    make_agent("lander", "none", 1, fresh)
    read_agent(fresh, "lander")
    damage(fresh, tensor)
    with pytest.raises(DamagedFile, match="'model' tensors do not match"):
        read_agent(fresh, "lander")


def test_a_damaged_agent_stops_the_scripts_with_one_line(tmp_path):
    copy = shipped_copy(tmp_path, "agents/lander/rlzoo/comm_seed1.pt")
    damage(copy, "actor.0.weight")
    proc = run_script(
        REPO / "ppo_comm_lander.py", "--eval-only", "--checkpoint", copy, cwd=tmp_path, check=False, subprocess_=True
    )  # the real command line: exit code, one line, no traceback
    assert_one_line_error(proc, str(copy), "do not match the SHA-256", "python -m envs.manifest")
    proc = run_script(
        REPO / "table1.py",
        "--agents-dir",
        tmp_path / "data" / "agents",
        "--domains",
        "lander",
        "--out-dir",
        tmp_path / "out",
        check=False,
        subprocess_=True,
    )
    assert_one_line_error(proc, str(copy), "damaged")
    assert not (tmp_path / "out" / "evals").exists()


def test_damaged_vae_checkpoints_and_embeddings_are_refused(tmp_path, tiny_workspace):
    from envs.encoder import MessageEncoder
    from envs.vae import MessageVAE, load_checkpoint, save_checkpoint

    copy = shipped_copy(tmp_path, "vae/lander_plain.pt")
    load_checkpoint(copy)
    data = bytearray(copy.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 400] = bytes(400)
    copy.write_bytes(bytes(data))
    with pytest.raises(DamagedFile, match="MANIFEST.json"):
        MessageEncoder(copy)
    fresh = tmp_path / "fresh.pt"  # a VAE saved now carries its digests
    config = {"embedding_dim": 384, "latent_dim": 2, "hidden_sizes": [256, 128]}
    save_checkpoint(fresh, MessageVAE(384, 2), torch.zeros(384), torch.ones(384), config)
    weights = torch.load(fresh, weights_only=True)["state_dict"]["encoder.0.weight"].numpy().tobytes()
    data = bytearray(fresh.read_bytes())
    start = data.find(weights)
    data[start : start + 400] = bytes(400)
    fresh.write_bytes(bytes(data))
    with pytest.raises(DamagedFile, match="'state_dict' tensors do not match"):
        load_checkpoint(fresh)
    # embeddings written now carry the SHA-256 of the array
    embeddings = tmp_path / "lander.npz"
    shutil.copy(tiny_workspace["embeddings"] / "lander.npz", embeddings)
    vectors = load_embeddings(embeddings)["embeddings"]
    data = bytearray(embeddings.read_bytes())
    start = data.find(vectors.tobytes()[:64])
    data[start : start + 4] = bytes(4)
    embeddings.write_bytes(bytes(data))
    with pytest.raises(DamagedFile, match="cannot be read as an embeddings file .*CRC"):  # the zip's own check
        load_embeddings(embeddings)
    data[start : start + 4] = vectors.tobytes()[:4]  # intact again, but with a digest of other values
    embeddings.write_bytes(bytes(data))
    arrays = dict(np.load(embeddings))
    np.savez(embeddings, **{**arrays, "embeddings_sha256": np.array(array_digest(arrays["embeddings"] + 1))})
    with pytest.raises(DamagedFile, match="embeddings do not match the SHA-256"):
        load_embeddings(embeddings)


def test_the_manifest_lists_the_shipped_files_with_their_digests(tmp_path):
    # every file the manifest lists is there, byte for byte; files shipped since it was written may be unlisted
    # (python -m envs.manifest --check lists them), so this test does not fail while shipments are under way
    damaged, gone, _ = check()
    assert not damaged and not gone, (damaged, gone)
    listed = json.loads((REPO / "data" / "MANIFEST.json").read_text())["files"]
    assert "agents/lander/rlzoo/comm_seed1.pt" in listed and "vae/lander.pt" in listed and "embeddings/merge.npz" in listed
    # the command: it writes, and --check compares (exit 1 on a file that differs, is gone, or is not listed)
    root = tmp_path / "data"
    (root / "agents").mkdir(parents=True)
    write(root / "agents" / "a.json", "{}")
    write(root / "b.json", "[]")
    proc = run_script("-m", "envs.manifest", "--root", root)
    assert "2 files" in proc.stdout and run_script("-m", "envs.manifest", "--root", root, "--check").returncode == 0
    write(root / "b.json", "[1]")
    write(root / "agents" / "new.pt", "x")
    (root / "agents" / "a.json").unlink()
    proc = run_script("-m", "envs.manifest", "--root", root, "--check", check=False)
    assert proc.returncode == 1 and "1 differ, 1 gone, 1 not listed" in proc.stdout
    assert check(root) == (["b.json"], ["agents/a.json"], ["agents/new.pt"])
    write_manifest(root)
    assert check(root) == ([], [], [])


# row 4: a truncated .pt gave OSError: [Errno 22], random bytes torch's advice to retry with weights_only=False
def test_truncated_and_random_files_are_named_for_what_they_are(tmp_path):
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(SHIPPED.read_bytes()[:20_000])
    proc = run_script(REPO / "ppo_comm_lander.py", "--eval-only", "--checkpoint", truncated, cwd=tmp_path, check=False)
    assert_one_line_error(proc, str(truncated), "a truncated or damaged PyTorch file", "expected a lander agent")
    noise = tmp_path / "noise.pt"
    noise.write_bytes(np.random.default_rng(0).bytes(5000))
    proc = run_script(REPO / "ppo_comm_merge.py", "--resume", noise, cwd=tmp_path, check=False, subprocess_=True)
    assert_one_line_error(proc, "not a PyTorch file", "expected a merge run checkpoint")
    assert not (tmp_path / "runs").exists()
    # --debug (or SEEDS_DEBUG=1) shows the traceback as well
    proc = run_script(REPO / "ppo_comm_merge.py", "--resume", noise, cwd=tmp_path, check=False, env={"SEEDS_DEBUG": "1"})
    assert proc.returncode == 2 and "Traceback" in proc.stderr and "CheckpointError" in proc.stderr
    with pytest.raises(CheckpointError, match="not a PyTorch file"):
        from envs.vae import load_checkpoint

        load_checkpoint(noise)


# row 5: a merge checkpoint given to ppo_comm_lander.py --eval-only (and the reverse): KeyError 'zone_penalty' / 'side'
@pytest.mark.parametrize("script, other", [("lander", "merge"), ("merge", "lander")])
def test_a_checkpoint_of_the_other_domain_is_named(tmp_path, script, other):
    checkpoint = REPO / "data" / "agents" / other / ("comm_plain_seed1.pt" if other == "merge" else "none_seed1.pt")
    proc = run_script(REPO / f"ppo_comm_{script}.py", "--eval-only", "--checkpoint", checkpoint, cwd=tmp_path, check=False)
    assert_one_line_error(
        proc,
        f"is a shipped {other} agent",
        f"takes a {script} agent",
        f"python ppo_comm_{other}.py --eval-only --checkpoint {checkpoint}",
    )
    with pytest.raises(CheckpointError, match="message-VAE checkpoint"):
        read_agent(REPO / "data" / "vae" / f"{script}.pt", script)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished lander run (none, 512 steps on 2 envs, 2 evaluation episodes): (its directory, its process)."""
    root = tmp_path_factory.mktemp("finished")
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--comm-mode",
        "none",
        "--total-timesteps",
        "512",
        "--num-envs",
        "2",
        "--eval-episodes",
        "2",
        "--save-every",
        "1",
        cwd=root,
    )
    return find_run(root, "DangerZoneLander-v0__ppo_comm_lander", "none"), proc


def test_the_progress_line_shows_the_recent_return(finished_run):
    _, proc = finished_run
    line = next(line for line in proc.stdout.splitlines() if line.startswith("iteration 2/2"))
    assert "SPS" in line and "ETA" in line and "return " in line
    assert "episodes)" in line or "no episode finished yet" in line


# row 6: --resume of a finished run with a larger --total-timesteps dropped every option, then redid eval.json
def test_resume_continues_with_the_runs_args_and_keeps_its_evaluation(finished_run):
    run, _ = finished_run
    evaluation = (run / "eval.json").read_bytes()
    proc = run_script(REPO / "ppo_comm_lander.py", "--resume", run / "agent.pt", cwd=run.parent.parent)
    assert "nothing to do" in proc.stdout and "eval on" not in proc.stdout
    assert (run / "eval.json").read_bytes() == evaluation
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--resume",
        run / "agent.pt",
        "--learning-rate",
        "0.001",
        "--num-envs",
        "4",
        cwd=run.parent.parent,
        check=False,
    )
    assert_one_line_error(proc, "--learning-rate (the run has 0.00025)", "--num-envs (the run has 2)", "cannot change")
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--resume",
        run / "agent.pt",
        "--total-timesteps",
        "256",
        cwd=run.parent.parent,
        check=False,
    )
    assert_one_line_error(proc, "below the run's 512")
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--resume",
        run / "agent.pt",
        "--total-timesteps",
        "1024",
        "--eval-episodes",
        "3",
        cwd=run.parent.parent,
    )
    assert "resuming" in proc.stdout and "iteration 4/4" in proc.stdout
    saved = torch.load(run / "agent.pt", weights_only=True)
    assert (saved["iteration"], saved["global_step"]) == (4, 1024)
    assert saved["args"]["num_envs"] == 2 and saved["args"]["total_timesteps"] == 1024, "the run's Args, raised"
    assert (run / "eval_step512.json").read_bytes() == evaluation, "the earlier evaluation is kept"
    assert len(json.loads((run / "eval.json").read_text())["episodes"]) == 3


# row 7: --resume of a shipped agent: KeyError 'optimizer', after a TensorBoard events file was left in data/agents/lander/
def test_resume_of_a_shipped_agent_is_refused_and_writes_nothing(tmp_path):
    before = set(SHIPPED.parent.glob("events.out.tfevents*"))
    proc = run_script(REPO / "ppo_comm_lander.py", "--resume", SHIPPED, cwd=tmp_path, check=False)
    assert_one_line_error(proc, str(SHIPPED), "no optimizer state", "--eval-only --checkpoint")
    assert set(SHIPPED.parent.glob("events.out.tfevents*")) == before and not (tmp_path / "runs").exists()


# row 8: --eval-only of comm_seed1 then comm_seed2 with my.json both wrote data/agents/lander/eval_my.json (and the GIF)
def test_eval_only_writes_under_runs_named_after_the_agent_and_the_messages(tmp_path):
    mine = write(tmp_path / "my.json", MINE)
    shipped = set(LEGACY.iterdir())
    for seed in (1, 2):
        run_script(
            REPO / "ppo_comm_lander.py",
            "--eval-only",
            "--checkpoint",
            LEGACY / f"none_seed{seed}.pt",
            "--eval-messages",
            mine,
            "--eval-episodes",
            "1",
            cwd=tmp_path,
        )
    for seed in (1, 2):  # (the GIF beside it: test_lander.test_eval_only_with_my_messages_and_video)
        out = tmp_path / "runs" / "evals" / f"lander_zone_penalty1_none_seed{seed}__my.json"
        assert json.loads(out.read_text())["checkpoint"] == str(LEGACY / f"none_seed{seed}.pt")
    assert set(LEGACY.iterdir()) == shipped


# row 9: `python vae_train.py --domain lander` defaulted to the shipped data/vae/lander.pt
def test_vae_train_writes_under_runs_unless_told(tiny_workspace, tmp_path):
    shipped = sha(REPO / "data" / "vae" / "lander_plain.pt")
    run_script(
        REPO / "vae_train.py",
        "--domain",
        "lander",
        "--messages-dir",
        tiny_workspace["messages"],
        "--embeddings-dir",
        tiny_workspace["embeddings"],
        "--epochs",
        "3",
        "--log-every",
        "3",
        cwd=tmp_path,
    )
    assert (tmp_path / "runs" / "vae" / "lander_plain.pt").exists()
    assert (tmp_path / "runs" / "vae" / "lander_plain_metrics.json").exists()
    assert sha(REPO / "data" / "vae" / "lander_plain.pt") == shipped


# row 10: "左边危险" and "右边危险" (or emoji) became [UNK] pieces and encoded alike, silently
def test_messages_sbert_cannot_read_are_refused(session_encoder, tmp_path):
    from envs.encoder import MessageEncoder

    plain = REPO / "data" / "vae" / "lander_plain.pt"
    encoder = session_encoder(plain)
    for unreadable in ("左边危险", "🔥🔥🔥", "ok 🔥 ⚠️ 🚀"):
        with pytest.raises(UnreadableMessage, match=r"word pieces are unknown to all-MiniLM-L6-v2"):
            encoder.encode(["keep right", unreadable])
    encoder.encode(["¡Cuidado! peligro a la izquierda ⚠️", "ok 🔥"])  # mostly known pieces: read
    lenient = MessageEncoder(plain, on_unknown="ignore")
    np.testing.assert_array_equal(lenient.encode_one("左边危险"), lenient.encode_one("右边危险"))  # why they are refused
    with pytest.warns(UserWarning, match="unknown to all-MiniLM-L6-v2"):
        MessageEncoder(plain, on_unknown="warn").encode(["右边危险"])
    assert "Any Unicode text works" not in MessageEncoder.__doc__
    # the same for a messages file, named in the error
    chinese = write(tmp_path / "zh.json", {**MINE, "left": ["左边危险"]})
    with pytest.raises(UnreadableMessage, match=f"{chinese}: intent left: '左边危险'"):
        check_source(encoder, MessageSource.from_file(chinese, "lander"))
    proc = run_script(
        REPO / "ppo_comm_lander.py",
        "--eval-only",
        "--checkpoint",
        REPO / "data" / "agents" / "lander" / "rlzoo" / "comm_plain_seed1.pt",
        "--eval-messages",
        chinese,
        cwd=tmp_path,
        check=False,
    )
    assert_one_line_error(proc, str(chinese), "'左边危险'", "--on-unknown")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MessageSource.from_file(chinese, "lander")  # the file itself is well formed: the encoder is what cannot read it


def one_line(capsys, path):
    """What ``MessageSource.from_file(path)`` says inside a script's ``bad_input_exits``: the line and the exit code."""
    with pytest.raises(SystemExit) as stop, bad_input_exits():
        MessageSource.from_file(path, "lander")
    lines = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(lines) == 1, lines
    return lines[0]


# row 11: a messages file that is not JSON: a JSONDecodeError traceback that did not name the file
def test_a_messages_file_that_is_not_json_is_named(tmp_path, capsys, agents):
    bad = write(tmp_path / "notes.json", '{"left": ["keep right"],\n "right": ["keep left"')
    line = one_line(capsys, bad)
    assert line.startswith(f"error: {bad}: not JSON (") and "line 2" in line
    proc = table1(agents, "--domains", "lander", "--messages", f"lander={bad}", "--out-dir", tmp_path / "out", check=False)
    assert_one_line_error(proc, str(bad), "not JSON")


# row 12: missing intent, empty phrasing, a 10,000-character phrasing, a list: the right words, but as a traceback
@pytest.mark.parametrize(
    "content, rule",
    [
        ({"left": ["keep right"], "right": ["keep left"], "center": ["go around"]}, "no phrasings for none"),
        ({**MINE, "none": [""]}, "intent none, phrasing 1: '': empty or whitespace-only"),
        ({**MINE, "right": ["ok", "x" * 10_000]}, "(10000 characters): longer than 300 characters"),
        (["keep right", "keep left"], "holds a JSON list, expected an object"),
        ({**MINE, "up": ["go up"]}, "unknown intents 'up'; lander has left, right, center, none"),
        ({**MINE, "left": "keep right"}, "intent 'left' holds a str, expected a list"),
        ({**MINE, "left": [3]}, "not a string but a int"),
        ({"merge": MINE_MERGE}, "has sections for merge, none for lander"),
    ],
)
def test_other_bad_messages_files_end_in_one_line(tmp_path, capsys, content, rule):
    path = write(tmp_path / "mine.json", content)
    line = one_line(capsys, path)
    assert line.startswith(f"error: {path}") and rule in line and len(line) < 300, line


def test_the_cli_error_path_end_to_end(tmp_path, agents):
    long = write(tmp_path / "long.json", {**MINE, "left": ["x" * 10_000]})
    proc = table1(agents, "--domains", "lander", "--messages", f"lander={long}", "--out-dir", tmp_path / "out", check=False)
    line = assert_one_line_error(proc, str(long), "phrasing 1", "longer than 300 characters")
    assert "x" * 100 not in line
    assert quote("x" * 10_000) == repr("x" * 76)[:-1] + "... (10000 characters)"
    with pytest.raises(MessagesError, match="no such file"):
        MessageSource.resolve(str(tmp_path / "missing.json"), "lander")


# options each script's --help must list (beside its docstring)
FLAGS = {
    "vae_train.py": ("--domain", "--latent-dim", "--intent-weight", "--beta", "--epochs", "--seed", "--out"),
    "gen_messages.py": ("--backend", "--base-url", "--sbert-model", "--n-per-intent", "--split", "--force"),
}
SCRIPTS = ["ppo_comm_lander.py", "ppo_comm_merge.py", "table1.py", "robustness.py", "vae_train.py", "gen_messages.py"]


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_says_what_the_script_does(script):
    import ast

    docstring = ast.get_docstring(ast.parse((REPO / script).read_text()))
    assert docstring, f"{script} has no docstring"
    first = " ".join(docstring.split("\n\n")[0].split())
    help_text = run_script(REPO / script, "--help").stdout
    for flag in FLAGS.get(script, ()):
        assert flag in help_text, (script, flag)
    usage, rest = help_text.split("\n", 1)
    assert usage.startswith("usage:") and " ".join(rest.split()).startswith(first), (first, rest[:300])
    if script.startswith("ppo_comm"):
        for computed in ("--batch-size", "--minibatch-size", "--num-iterations"):
            assert computed not in help_text
        flag = help_text[help_text.index("--torch-deterministic") : help_text.index("--cuda")]
        assert "cudnn.deterministic" in flag and "=False" not in flag
    domains = "--domains [{" + ",".join(DOMAINS) + "}"  # every registered domain (envs/domains), in its order
    if script == "table1.py":
        assert domains in help_text
    if script == "robustness.py":
        assert "--sections [{scenarios,partners,encoders,timing}" in help_text
        assert domains in help_text
