"""Sweep the paper's plain VAE: held-out intent accuracy over what the paper leaves open, one axis at a time.

    python plain_vae_sweep.py                                   # the shipped sweep -> results/plain_vae/
    python plain_vae_sweep.py --seeds 1 --axes beta             # a quick one       -> runs/plain_vae_sweep__<time>/
    python plain_vae_sweep.py --axes sbert_model --sbert-models /path/to/all-mpnet-base-v2 --out results/plain_vae/encoders

Each point trains a plain VAE (``envs.vae.fit_vae``, as ``vae_train.py --intent-weight 0`` does: no intent head,
no labels) with every setting at today's default except the swept one, and scores its latent means by nearest
centroid (centroids of the fitted train phrasings, scored on the `test` split, i.e. unseen wording), with the
confusion matrix and the coarse questions of ``COARSE``; the frozen SBERT embeddings of the same phrasings are
scored beside it. Intent labels are used for scoring only; the subsets of the corpus axes are drawn without them.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import tyro

from envs.cli import InputError, bad_input_exits
from envs.domains import DOMAINS
from envs.embeddings import embedding_hash, embeddings_path, load_embeddings
from envs.files import git_commit, write_json_atomic
from envs.messages import INTENTS, load_corpus, normalise
from envs.vae import MessageVAE, fit_vae

DEFAULT_OUT = Path("results/plain_vae")
AXES = ("latent_dim", "beta", "styles", "train_fraction", "sbert_model")
# coarse questions: name -> {intent: coarse answer}; a test phrasing of those intents is scored by the nearest of
# those intents' centroids, the answer read through the map
COARSE = {
    "lander": {
        "zone vs none": {"left": "zone", "right": "zone", "center": "zone", "none": "none"},
        "center vs side": {"left": "side", "right": "side", "center": "center"},
        "left vs right": {"left": "left", "right": "right"},
    },
    "merge": {"left vs right": {"left": "left", "right": "right"}},
    "overcooked": {
        "mixed vs single": {"onion": "single", "tomato": "single", "mixed": "mixed"},
        "onion vs tomato": {"onion": "onion", "tomato": "tomato"},
    },
}


@dataclass
class Args:
    # I/O
    domains: tuple[str, ...] = ("lander", "merge")
    """corpora to sweep (lander, merge, overcooked)"""
    embeddings_dir: str = "data/embeddings"
    """where gen_messages.py wrote <domain>.npz"""
    messages_dir: str = "data/messages"
    """the corpus (to check the embeddings are up to date) and drafts/ with the style tag of every phrasing"""
    out: str = ""
    """folder for sweep.json and the plots; default results/plain_vae/ for a run with all defaults, else
    runs/plain_vae_sweep__<time>/ (a run that differs from the defaults never writes over the shipped sweep)"""
    seeds: tuple[int, ...] = (1, 2, 3)
    """seeds of each point (initialisation, shuffling, noise and the corpus subsets)"""

    # the axes, each swept with the others at today's values
    axes: tuple[str, ...] = AXES
    """which axes to sweep (latent_dim, beta, styles, train_fraction, sbert_model)"""
    latent_dims: tuple[int, ...] = (2, 4, 8, 32)
    """latent sizes"""
    betas: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
    """weights of the KL term"""
    style_counts: tuple[int, ...] = (1, 3, 6, 12)
    """how many of the corpus's 12 style tags the train phrasings are drawn from (the styles drawn per seed)"""
    style_phrasings: int = 24
    """train phrasings per intent on the styles axis, on average (the same for every style count, so that only
    diversity changes; drawn without labels from the chosen styles' train phrasings, 24 x intents of them)"""
    train_fractions: tuple[float, ...] = (0.1, 0.25, 0.5, 1.0)
    """fractions of the train split, drawn uniformly (without labels)"""
    sbert_models: tuple[str, ...] = ()
    """other sentence-transformers models (local folders with model.safetensors, no pickled weights) to embed the
    corpus with, beside the shipped embeddings' all-MiniLM-L6-v2; cached under runs/plain_vae/embeddings/"""
    validation_fraction: float = 0.0
    """hold this fraction of the train split (drawn without labels) out of every VAE and score it too: the data to
    choose a setting on, never test"""

    # today's VAE (vae_train.py's defaults; the swept axis overrides its own)
    epochs: int = 400
    """passes over the fitted phrasings"""
    batch_size: int = 64
    """phrasings per gradient step"""
    learning_rate: float = 1e-3
    """Adam step size"""
    beta: float = 1.0
    """weight of the KL term"""
    hidden_sizes: tuple[int, ...] = (256, 128)
    """encoder MLP widths (the decoder mirrors them)"""


def style_tags(domain: str, messages_dir: Path, texts: list[str], intents: list[str]) -> np.ndarray:
    """The style tag of every phrasing, from the raw drafts ``<messages_dir>/drafts/<domain>_batch*.json``."""
    tags = {}
    for path in sorted((messages_dir / "drafts").glob(f"{domain}_batch*.json")):
        for intent, items in json.loads(path.read_text()).items():
            for item in items:
                tags.setdefault((intent, normalise(item["text"])), item["style"])
    missing = [t for t, i in zip(texts, intents) if (i, normalise(t)) not in tags]
    if missing:
        raise InputError(f"{messages_dir}/drafts: no style tag for {len(missing)} {domain} phrasings (e.g. {missing[0]!r})")
    return np.array([tags[(i, normalise(t))] for t, i in zip(texts, intents)])


def load_encoder_embeddings(model_path: str, domain: str, texts: list[str]) -> tuple[np.ndarray, dict]:
    """The corpus embedded with another local SBERT model, safetensors weights only; cached by weights and texts."""
    folder = Path(model_path)
    weights = folder / "model.safetensors"
    pickled = [p.name for p in folder.rglob("*") if p.suffix in (".bin", ".pt", ".pth", ".pkl", ".ckpt")]
    if not weights.is_file() or pickled:
        raise InputError(f"{folder}: need a sentence-transformers folder with model.safetensors and no pickled weights")
    digest = hashlib.sha256(weights.read_bytes()).hexdigest()
    key = hashlib.sha256(json.dumps([digest, texts]).encode()).hexdigest()[:16]
    cache = Path("runs/plain_vae/embeddings") / f"{folder.name}__{domain}__{key}.npz"
    info = {"name": folder.name, "path": str(folder), "safetensors_sha256": digest}
    if cache.exists():
        return np.load(cache)["embeddings"], info
    from envs.sbert import encode_texts, load_sbert

    print(f"  embedding {len(texts)} {domain} phrasings with {folder.name} (once; cached in {cache})", flush=True)
    embeddings = encode_texts(load_sbert(str(folder)), texts)
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, embeddings=embeddings)
    return embeddings, info


def score(features, intent_ids, fit_mask, test_mask, intents, domain) -> dict:
    """Nearest-centroid accuracy, confusion matrix and coarse-question accuracies on ``test_mask``."""
    classes = sorted(set(intent_ids[fit_mask].tolist()))
    centroids = np.stack([features[fit_mask & (intent_ids == k)].mean(0) for k in classes])
    distances = ((features[test_mask][:, None, :] - centroids[None]) ** 2).sum(-1)  # (test, classes)
    truth = intent_ids[test_mask]
    predicted = np.array(classes)[distances.argmin(1)]
    confusion = np.zeros((len(intents), len(intents)), dtype=int)
    np.add.at(confusion, (truth, predicted), 1)
    out = {"accuracy": float((predicted == truth).mean()), "confusion": confusion.tolist(), "coarse": {}}
    for question, answer in COARSE.get(domain, {}).items():
        allowed = [c for c, k in enumerate(classes) if intents[k] in answer]
        rows = np.isin(truth, [classes[c] for c in allowed])
        nearest = np.array(classes)[np.array(allowed)[distances[rows][:, allowed].argmin(1)]]
        said = [answer[intents[k]] for k in nearest]
        out["coarse"][question] = float(np.mean([s == answer[intents[k]] for s, k in zip(said, truth[rows])]))
    return out


def plan(args: Args, domain: str, encoder_names: list[str]) -> list[tuple[str, object, dict]]:
    """(axis, value, setting) of every point of ``domain``; a setting is the defaults with one value changed."""
    base = {
        "latent_dim": DOMAINS[domain].latent_dim,
        "beta": args.beta,
        "styles": 0,  # 0: the whole train split, every style
        "train_fraction": 1.0,
        "sbert_model": encoder_names[0],
    }
    values = {
        "latent_dim": args.latent_dims,
        "beta": args.betas,
        "styles": args.style_counts,
        "train_fraction": args.train_fractions,
        "sbert_model": encoder_names,
    }
    return [(axis, value, {**base, axis: value}) for axis in args.axes for value in values[axis]]


def fit_subset(setting, seed, n_intents, train_mask, styles) -> tuple[np.ndarray, list[str]]:
    """The train phrasings a point fits on (a mask), and the styles they were drawn from; chosen without labels."""
    rng = np.random.default_rng([seed, 2024])
    members = np.flatnonzero(train_mask)
    chosen_styles = sorted(set(styles[members].tolist()))
    if setting["styles"]:
        chosen_styles = sorted(rng.choice(chosen_styles, size=setting["styles"], replace=False).tolist())
        members = members[np.isin(styles[members], chosen_styles)]
        members = rng.choice(members, size=min(len(members), n_intents * setting["_style_phrasings"]), replace=False)
    elif setting["train_fraction"] < 1.0:
        members = rng.choice(members, size=max(n_intents, round(setting["train_fraction"] * len(members))), replace=False)
    mask = np.zeros_like(train_mask)
    mask[members] = True
    return mask, chosen_styles


def train_plain_vae(x_fit: torch.Tensor, setting: dict, args: Args, seed: int) -> MessageVAE:
    """A plain VAE fitted to ``x_fit`` as vae_train.py fits one (same seeding): it is given no intent label."""
    torch.manual_seed(seed)
    model = MessageVAE(x_fit.shape[1], setting["latent_dim"], args.hidden_sizes)
    fit_vae(
        model,
        x_fit,
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        beta=setting["beta"],
        generator=torch.Generator().manual_seed(seed),
    )
    return model.eval()


def run_point(setting, seed, args, raw, intent_ids, train_mask, styles, intents, domain) -> dict:
    """Train one plain VAE and score it (and the frozen embeddings of the same phrasings)."""
    start = time.time()
    fit_mask, chosen_styles = fit_subset(setting, seed, len(intents), train_mask, styles)
    validation_mask = np.zeros_like(train_mask)
    if args.validation_fraction > 0:  # carved from the fitted phrasings, without labels
        rng = np.random.default_rng([seed, 65537])
        members = np.flatnonzero(fit_mask)
        validation_mask[rng.choice(members, size=round(args.validation_fraction * len(members)), replace=False)] = True
        fit_mask = fit_mask & ~validation_mask
    raw_t = torch.as_tensor(raw, dtype=torch.float32)
    mean, std = raw_t[fit_mask].mean(0), raw_t[fit_mask].std(0) + 1e-6  # as vae_train.py: fitted phrasings only
    x = (raw_t - mean) / std
    model = train_plain_vae(x[fit_mask], setting, args, seed)
    with torch.no_grad():
        mu, logvar = model.encode(x)
        recon = model.decoder(mu) * std + mean
    mu = mu.numpy()
    test_mask = ~train_mask
    point = {
        "seed": seed,
        "n_fit": int(fit_mask.sum()),
        "styles_used": chosen_styles,
        "latent": score(mu, intent_ids, fit_mask, test_mask, intents, domain),
        "sbert": score(raw, intent_ids, fit_mask, test_mask, intents, domain),
        "recon_cosine_test": float(torch.nn.functional.cosine_similarity(recon, raw_t, dim=1)[test_mask].mean()),
        "kl_per_latent_dim": (0.5 * (mu**2 + logvar.exp().numpy() - 1 - logvar.numpy())).mean(0).round(4).tolist(),
    }
    if args.validation_fraction > 0:
        point["latent_validation"] = score(mu, intent_ids, fit_mask, validation_mask, intents, domain)["accuracy"]
    point["seconds"] = round(time.time() - start, 1)
    return point


def summarise(points: list[dict]) -> dict:
    """Mean and SD over seeds of the latent's and the frozen embeddings' accuracies at each (axis, value)."""
    groups: dict = {}
    for p in points:
        groups.setdefault(p["axis"], {}).setdefault(str(p["value"]), []).append(p)
    out = {}
    for axis, by_value in groups.items():
        out[axis] = {}
        for value, ps in by_value.items():
            row = {"n_seeds": len(ps), "n_fit": int(np.mean([p["n_fit"] for p in ps]))}
            for part in ("latent", "sbert"):
                acc = [p[part]["accuracy"] for p in ps]
                row[part] = {"mean": float(np.mean(acc)), "sd": float(np.std(acc, ddof=1)) if len(acc) > 1 else 0.0}
                for question in ps[0][part]["coarse"]:
                    row[part][question] = float(np.mean([p[part]["coarse"][question] for p in ps]))
            if "latent_validation" in ps[0]:
                row["latent_validation"] = float(np.mean([p["latent_validation"] for p in ps]))
            out[axis][value] = row
    return out


def plot_axis(path: Path, axis: str, results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for k, (domain, result) in enumerate(results.items()):
        rows = result["summary"].get(axis)
        if not rows:
            continue
        labels = list(rows)
        xs = np.arange(len(labels))
        mean = np.array([rows[v]["latent"]["mean"] for v in labels])
        sd = np.array([rows[v]["latent"]["sd"] for v in labels])
        ax.errorbar(xs, mean, yerr=sd, color=f"C{k}", marker="o", capsize=3, label=f"{domain}: plain VAE latent")
        sbert = [rows[v]["sbert"]["mean"] for v in labels]
        ax.plot(xs, sbert, color=f"C{k}", ls="--", marker=".", label=f"{domain}: frozen SBERT")
        ax.axhline(1 / len(result["intents"]), color=f"C{k}", ls=":", lw=0.8)
        ax.set_xticks(xs, labels)
    names = {"styles": "styles in the train phrasings (same count)", "train_fraction": "fraction of the train split"}
    ax.set_xlabel(names.get(axis, axis))
    ax.set_ylabel("held-out intent accuracy (nearest centroid)")
    ax.set_title(f"plain VAE: {axis} (others at today's values; mean ± SD over seeds; dotted: chance)", fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, format="png")
    tmp.replace(path)
    plt.close(fig)


def output_dir(args: Args) -> Path:
    """Where this run writes: the shipped folder only for a run with every default (or an explicit --out)."""
    defaults = asdict(Args()) == {**asdict(args), "out": ""}
    if args.out:
        out = Path(args.out)
        if out.resolve() == DEFAULT_OUT.resolve() and not defaults:
            raise InputError(f"--out {args.out}: the shipped sweep is written only by a run with every default")
        return out
    return DEFAULT_OUT if defaults else Path(f"runs/plain_vae_sweep__{int(time.time())}")


if __name__ == "__main__":
    script_start = time.time()
    args = tyro.cli(Args, description=__doc__)
    torch.set_num_threads(1)  # a small MLP: one thread is as fast, and leaves the other cores alone
    torch.use_deterministic_algorithms(True)
    with bad_input_exits():
        unknown = [a for a in args.axes if a not in AXES] + [d for d in args.domains if d not in DOMAINS]
        if unknown:
            raise InputError(
                f"unknown axis or domain {unknown[0]!r}: axes are {', '.join(AXES)}; domains {', '.join(DOMAINS)}"
            )
        out_dir = output_dir(args)
        inputs = {}
        for domain in args.domains:
            data = load_embeddings(embeddings_path(domain, args.embeddings_dir))
            corpus = load_corpus(domain, args.messages_dir, check_sizes=False)
            if data["content_hash"] != embedding_hash(corpus, data["sbert_model"]):
                raise InputError(
                    f"the embeddings in {args.embeddings_dir} are stale: run `python gen_messages.py --domain {domain}`"
                )
            texts, labels = [str(t) for t in data["texts"]], [str(i) for i in data["intents"]]
            styles = style_tags(domain, Path(args.messages_dir), texts, labels)
            encoders = {data["sbert_model"]: (data["embeddings"], {"name": data["sbert_model"], "shipped": True})}
            inputs[domain] = (data, texts, labels, styles, encoders)
    print(f"writing to {out_dir}/", flush=True)
    results, encoder_info = {}, {}
    for domain, (data, texts, labels, styles, encoders) in inputs.items():
        if "sbert_model" in args.axes:
            for model_path in args.sbert_models:
                embeddings, info = load_encoder_embeddings(model_path, domain, texts)
                encoders[info["name"]] = (embeddings, info)
                encoder_info[info["name"]] = info
        intents = list(INTENTS[domain])
        intent_ids = np.array([intents.index(i) for i in labels])  # for scoring only
        train_mask = data["split"] == "train"
        points, done = [], {}
        todo = plan(args, domain, list(encoders))
        total = len(todo) * len(args.seeds)
        for n, (seed, (axis, value, setting)) in enumerate(((s, p) for s in args.seeds for p in todo), 1):
            key = (seed, json.dumps(setting, sort_keys=True))
            if key not in done:  # the default setting is on every axis: trained once per seed
                setting = {**setting, "_style_phrasings": args.style_phrasings}
                done[key] = run_point(
                    setting, seed, args, encoders[setting["sbert_model"]][0], intent_ids, train_mask, styles, intents, domain
                )
            point = {"axis": axis, "value": value, **done[key]}
            points.append(point)
            elapsed = time.time() - script_start
            print(
                f"[{domain} {n}/{total}] {axis}={value} seed {seed}: latent {point['latent']['accuracy']:.3f}, "
                f"frozen SBERT {point['sbert']['accuracy']:.3f} ({point['n_fit']} phrasings, {point['seconds']}s; "
                f"{elapsed:.0f}s so far)",
                flush=True,
            )
        results[domain] = {
            "intents": intents,
            "latent_dim_default": DOMAINS[domain].latent_dim,
            "n_train": int(train_mask.sum()),
            "n_test": int((~train_mask).sum()),
            "coarse_questions": {q: sorted(set(a)) for q, a in COARSE.get(domain, {}).items()},
            "summary": summarise(points),
            "points": points,
        }
        report = {
            "command": "python " + " ".join(sys.argv),
            "args": asdict(args),
            "git_commit": git_commit(),
            "scoring": "nearest centroid of the fitted phrasings' latent means (or frozen embeddings), on the test split",
            "encoders": encoder_info,
            "domains": results,
            "wall_seconds": round(time.time() - script_start, 1),
        }
        write_json_atomic(out_dir / "sweep.json", report)  # after every domain: a stop keeps what is done
    for axis in args.axes:
        if any(result["summary"].get(axis) for result in results.values()):
            plot_axis(out_dir / f"{axis}.png", axis, results)
    print(f"wrote {out_dir}/sweep.json and a plot per axis in {time.time() - script_start:.0f}s")
