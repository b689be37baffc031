"""Stage 1b: train the message VAE on the Sentence-BERT embeddings of the corpus `train` split.

    python gen_messages.py --domain lander        # embeddings first (instant if up to date)
    python vae_train.py --domain lander --intent-weight 0     # the paper's plain VAE -> runs/vae/lander_plain.pt
    python vae_train.py --domain lander --intent-weight 1     # intent-aware VAE      -> runs/vae/lander.pt
    python vae_train.py --domain lander --intent-weight 5 --finetune-epochs 20 --augment-copies 1   # robust one
    python vae_train.py --domain lander --out data/vae/lander_plain.pt   # replace a shipped one, then:
    python -m envs.manifest                                               # record it in data/MANIFEST.json

Writes the checkpoint (weights + full config, loadable with torch.load(weights_only=True)), a metrics
JSON beside it (reconstruction cosine and held-out intent accuracy on the `test` split, i.e. wording
never used in training), for a 2-d latent a scatter plot PNG, and TensorBoard curves under runs/.

`--intent-weight` is our extension beyond the paper: an auxiliary linear intent classifier on the
latent mean, which keeps the intents apart when SBERT's geometry is dominated by wording style.
"""

from __future__ import annotations

import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

from envs.adapter import add_lora, load_adapted_sbert, lora_state, unwrap_lora
from envs.cli import InputError, bad_input_exits
from envs.domains import CORPORA, CorpusName
from envs.embeddings import embedding_hash, embeddings_path, load_embeddings
from envs.files import git_commit, write_json_atomic
from envs.messages import INTENTS, MIRRORED_INTENTS, load_corpus, mirror_phrasing, normalise
from envs.partners import add_typos, add_wrong_clause, augment
from envs.sbert import encode_texts, load_sbert, sbert_dimension
from envs.spelling import SpellingCorrector, known_words, vocabulary
from envs.vae import MessageVAE, fit_vae, load_checkpoint, save_checkpoint

COMMIT = git_commit()  # read at start: a checkout during a long run must not change what its checkpoint records


@dataclass
class Args:
    # I/O
    domain: CorpusName = "lander"
    """which corpus to encode"""
    embeddings_dir: str = "data/embeddings"
    """where gen_messages.py wrote <domain>.npz"""
    messages_dir: str = "data/messages"
    """the corpus, to check that the embeddings are up to date with it"""
    out: str = ""
    """checkpoint path; default runs/vae/<domain>.pt, or runs/vae/<domain>_plain.pt for a plain VAE (--intent-weight
    0, no fine-tuning), runs/vae/<domain>_robust.pt with --augment-copies. The shipped ones in data/vae/ are
    replaced only when named here"""
    exp_name: str = "vae"
    """name of this experiment in the TensorBoard run name"""
    seed: int = 1
    """seed of initialisation, shuffling and the reparameterisation noise"""
    log_every: int = 50
    """epochs between progress lines and held-out evaluations"""
    debug: bool = False
    """on bad input (stale or damaged embeddings, a foreign --adapter-from) show the traceback too (or SEEDS_DEBUG=1)"""

    # model
    latent_dim: int = 0
    """latent size; 0 = the domain's (envs/domains: the paper's 2 for lander, 32 for merge; ours 8 for overcooked)"""
    hidden_sizes: tuple[int, ...] = (256, 128)
    """encoder MLP widths (the decoder mirrors them)"""

    # optimisation
    epochs: int = 400
    """passes over the train split"""
    batch_size: int = 64
    """phrasings per gradient step"""
    learning_rate: float = 1e-3
    """Adam step size"""
    beta: float = 1.0
    """weight of the KL term (1 = the standard VAE of Kingma & Welling)"""
    intent_weight: float = 0.0
    """weight of the auxiliary intent classifier on the latent mean; 0 = the paper's plain VAE (our extension)"""

    # SBERT fine-tuning (our extension; 0 epochs = frozen SBERT as in the paper)
    finetune_epochs: int = 0
    """epochs of LoRA fine-tuning of SBERT on the train split's intents before the VAE is trained"""
    lora_rank: int = 8
    """rank of the low-rank update of each SBERT linear layer"""
    lora_alpha: float = 16.0
    """LoRA scale numerator: the update is (alpha / rank) * B A"""
    finetune_lr: float = 2e-3
    """AdamW step size of the LoRA factors and the intent head"""
    finetune_batch_size: int = 32
    """phrasings per fine-tuning step"""
    finetune_temperature: float = 0.1
    """softmax temperature of the intent head on the unit-norm embedding"""
    finetune_mirror: bool = True
    """also fine-tune on left<->right mirror images of the train phrasings (never on one equal to any corpus phrasing)"""
    adapter_from: str = ""
    """reuse the SBERT adapter of this VAE checkpoint instead of fine-tuning again (e.g. to try other VAE settings)"""

    # noise augmentation: the robust encoder (beyond the paper; 0 copies = off, as the shipped encoders)
    augment_copies: int = 0
    """noisy copies of every train phrasing (envs.partners.augment, with sentences no evaluation uses): drawn afresh
    each fine-tuning epoch beside the clean ones, and embedded once for the VAE"""
    augment_max_typo_rate: float = 0.35
    """each copy's letter-typo rate is drawn uniformly from [0, this]"""
    augment_chatter: float = 0.5
    """probability that a copy gets an irrelevant sentence"""
    augment_misleading: float = 0.25
    """probability that a copy gets a clause naming a wrong intent in passing ("The left exit was closed yesterday")"""
    augment_negation: float = 0.25
    """probability that a copy gets a clause denying a wrong intent ("Not the left side.")"""
    augment_consistency: float = 0.0
    """weight of a consistency term in the SBERT fine-tuning: 1 - the cosine between each noisy copy's embedding and
    its clean phrasing's (held fixed), pulling the two together (0: off, the intent loss alone)"""
    spelling_correction: bool = False
    """before SBERT reads a phrasing (here and in MessageEncoder), correct each word its tokenizer does not know to the
    nearest word of the fitted train phrasings (envs/spelling.py): the copies' typos are mostly undone before
    embedding (beyond the paper)"""
    validation_fraction: float = 0.0
    """hold this fraction of each intent's train phrasings out of fine-tuning and VAE training, and report the
    accuracy on them clean, at 10/20/30% typos and with a misleading clause: the data to tune on, never test (with
    --adapter-from, the adapter must have been fine-tuned with the same fraction and seed)"""


@torch.no_grad()
def evaluate(model, x, intent_ids, train_mask, mean, std, raw, baselines):
    """Reconstruction cosine (train/test) and held-out intent accuracy of the latent means and of ``baselines``."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.neighbors import NearestCentroid

    model.eval()
    mu, logvar = model.encode(x)
    recon = model.decoder(mu) * std + mean
    cosine = F.cosine_similarity(recon, raw, dim=1).numpy()
    mu_np = mu.numpy()
    test_mask = ~train_mask
    out = {
        "train": {"recon_cosine": float(cosine[train_mask].mean())},
        "test": {"recon_cosine": float(cosine[test_mask].mean())},
        "kl_per_latent_dim": (0.5 * (mu**2 + logvar.exp() - 1 - logvar)).mean(0).tolist(),
    }
    for name, features in (("latent", mu_np), *baselines.items()):
        centroid = NearestCentroid().fit(features[train_mask], intent_ids[train_mask])
        probe = LogisticRegression(max_iter=2000).fit(features[train_mask], intent_ids[train_mask])
        predicted = centroid.predict(features[test_mask])
        out[f"{name}_intent_accuracy_centroid"] = float((predicted == intent_ids[test_mask]).mean())
        out[f"{name}_intent_accuracy_logreg"] = float(probe.score(features[test_mask], intent_ids[test_mask]))
        if name == "latent":
            n = int(intent_ids.max()) + 1
            confusion = np.zeros((n, n), dtype=int)
            np.add.at(confusion, (intent_ids[test_mask], predicted), 1)
            out["latent_confusion_centroid"] = confusion.tolist()
    model.train()
    return out, mu_np


def finetune_phrasings(args, texts, intent_ids, train_mask, intents):
    """The (text, intent id) pairs SBERT is fine-tuned on: the train split, plus its left/right mirror images."""
    pairs = [(texts[i], int(intent_ids[i])) for i in np.flatnonzero(train_mask)]
    if args.finetune_mirror:
        taken = {normalise(t) for t in texts}  # a mirror equal to a test phrasing would leak unseen wording
        for text, k in list(pairs):
            if intents[k] in MIRRORED_INTENTS and (mirrored := mirror_phrasing(text)) and normalise(mirrored) not in taken:
                taken.add(normalise(mirrored))
                pairs.append((mirrored, intents.index(MIRRORED_INTENTS[intents[k]])))
    return pairs


def noisy_copies(args, pairs, intents, seed, read=None):
    """``--augment-copies`` noisy copies of each (text, intent id) pair, reproducible from ``seed``, each passed
    through ``read`` (the spelling correction) if given."""
    rng = np.random.default_rng([args.seed, seed, 7919])
    read = read or (lambda text: text)
    return [
        (
            read(
                augment(
                    text,
                    intents[k],
                    args.domain,
                    rng,
                    args.augment_max_typo_rate,
                    args.augment_chatter,
                    args.augment_misleading,
                    args.augment_negation,
                )
            ),
            k,
        )
        for text, k in pairs
        for _ in range(args.augment_copies)
    ]


def copy_sources(indices, pairs, copies) -> list[str]:
    """The clean phrasing of each noisy copy at ``indices`` of an epoch's ``pairs + noisy_copies(...)``: copy c of
    pair p sits at len(pairs) + p * copies + c."""
    return [pairs[(i - len(pairs)) // copies][0] for i in indices]


def finetune_sbert(args, sbert_model, pairs, texts, writer, read=None):
    """Our extension: LoRA-adapt SBERT so that the phrasings of each intent embed apart from the others.

    Trains on ``pairs`` of (text, intent id), with ``--augment-copies`` fresh noisy copies of each every epoch
    (and, with ``--augment-consistency``, each copy's embedding pulled toward its clean phrasing's); returns the
    adapted embeddings of all ``texts``, the adapter to store in the checkpoint, and the adapted model. ``read``
    (the spelling correction) is applied to every noisy copy.
    """
    sbert = load_sbert(sbert_model, fresh=True)
    wrapped = add_lora(sbert, args.lora_rank, args.lora_alpha)
    head = nn.Linear(sbert_dimension(sbert), len(INTENTS[args.domain]))
    parameters = [p for lora in wrapped.values() for p in (lora.A, lora.B)] + list(head.parameters())
    optimizer = torch.optim.AdamW(parameters, lr=args.finetune_lr)
    generator = torch.Generator().manual_seed(args.seed)
    intents = list(INTENTS[args.domain])
    print(
        f"fine-tuning SBERT: LoRA rank {args.lora_rank} on {len(wrapped)} layers "
        f"({sum(p.numel() for p in parameters[:-2]):,} parameters), {len(pairs)} phrasings"
        + (f" + {args.augment_copies} noisy copies of each" if args.augment_copies else "")
        + f", {args.finetune_epochs} epochs",
        flush=True,
    )
    sbert.train()
    start_time, step = time.time(), 0
    n_epoch = len(pairs) * (1 + args.augment_copies)
    total_steps = args.finetune_epochs * math.ceil(n_epoch / args.finetune_batch_size)
    for epoch in range(1, args.finetune_epochs + 1):
        epoch_pairs = pairs + noisy_copies(args, pairs, intents, epoch, read) if args.augment_copies else pairs
        labels = torch.tensor([k for _, k in epoch_pairs])
        permutation = torch.randperm(len(epoch_pairs), generator=generator)
        total, correct, consistency_total = 0.0, 0, 0.0
        for start in range(0, len(epoch_pairs), args.finetune_batch_size):
            # linear decay of the step size to 0 over the whole fine-tuning, as CleanRL anneals its LR
            step += 1
            optimizer.param_groups[0]["lr"] = args.finetune_lr * (1.0 - (step - 1) / total_steps)
            mb_inds = permutation[start : start + args.finetune_batch_size]
            z = sbert(sbert.preprocess([epoch_pairs[i][0] for i in mb_inds]))["sentence_embedding"]
            logits = head(z) / args.finetune_temperature
            loss = F.cross_entropy(logits, labels[mb_inds])
            noisy = [j for j, i in enumerate(mb_inds.tolist()) if i >= len(pairs)] if args.augment_consistency else []
            if noisy:
                sources = copy_sources([int(mb_inds[j]) for j in noisy], pairs, args.augment_copies)
                with torch.no_grad():
                    clean = sbert(sbert.preprocess(sources))["sentence_embedding"]
                consistency = (1.0 - F.cosine_similarity(z[noisy], clean, dim=1)).mean()
                loss = loss + args.augment_consistency * consistency
                consistency_total += consistency.item() * len(noisy)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(mb_inds)
            correct += int((logits.argmax(1) == labels[mb_inds]).sum())
        writer.add_scalar("losses/finetune_intent", total / len(epoch_pairs), epoch)
        writer.add_scalar("charts/finetune_train_accuracy", correct / len(epoch_pairs), epoch)
        if args.augment_consistency and args.augment_copies:
            writer.add_scalar("losses/finetune_consistency", consistency_total / (len(epoch_pairs) - len(pairs)), epoch)
        elapsed = time.time() - start_time
        print(
            f"  finetune epoch {epoch}/{args.finetune_epochs}  intent loss {total / len(epoch_pairs):.4f}  "
            f"train acc {correct / len(epoch_pairs):.3f}  ETA {elapsed / epoch * (args.finetune_epochs - epoch):.0f}s",
            flush=True,
        )
    sbert.eval()
    adapter = {"scale": args.lora_alpha / args.lora_rank, "state": lora_state(wrapped)}
    unwrap_lora(sbert, wrapped)
    return torch.as_tensor(encode_texts(sbert, texts)), adapter, sbert


@torch.no_grad()
def validation_accuracy(args, model, sbert, texts, intent_ids, fit_mask, validation_mask, mean, std, read=None):
    """Nearest-centroid intent accuracy (centroids of the fitted phrasings' latent means) on the validation
    phrasings: clean, with letter typos at 10/20/30%, and with a misleading clause (the training sentences,
    the domain's ``train_misleading``: the evaluation's are kept for the test split); each corrupted phrasing
    passes through ``read`` (the spelling correction) if given, as MessageEncoder would read it."""
    from sklearn.neighbors import NearestCentroid

    intents = list(INTENTS[args.domain])
    held = np.flatnonzero(validation_mask)

    def latent(batch):
        return model.encode((torch.as_tensor(encode_texts(sbert, batch)) - mean) / std)[0].numpy()

    centroid = NearestCentroid().fit(latent([texts[i] for i in np.flatnonzero(fit_mask)]), intent_ids[fit_mask])
    rng = np.random.default_rng([args.seed, 31337])
    variants = {"clean": [texts[i] for i in held]}
    for rate in (0.1, 0.2, 0.3):
        variants[f"typos {rate:g}"] = [add_typos(texts[i], rate, rng) for i in held]
    clauses = CORPORA[args.domain].train_misleading
    variants["misleading"] = [add_wrong_clause(texts[i], intents[intent_ids[i]], args.domain, clauses, 1.0, rng) for i in held]
    if read:  # the corrupted phrasings only: ``texts`` were read through it already
        variants = {name: batch if name == "clean" else [read(text) for text in batch] for name, batch in variants.items()}
    return {name: float((centroid.predict(latent(batch)) == intent_ids[held]).mean()) for name, batch in variants.items()}


def scatter_plot(path, mu, intents, intent_ids, train_mask, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    for k, intent in enumerate(intents):
        color = f"C{k}"
        sel = intent_ids == k
        ax.scatter(*mu[sel & train_mask].T, s=10, c=color, alpha=0.35, label=f"{intent} (train)")
        ax.scatter(*mu[sel & ~train_mask].T, s=22, c=color, marker="x", label=f"{intent} (test)")
    ax.set_xlabel("latent mean z1")
    ax.set_ylabel("latent mean z2")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)
    plt.close(fig)


if __name__ == "__main__":
    script_start = time.time()
    args = tyro.cli(Args, description=__doc__)
    args.latent_dim = args.latent_dim or CORPORA[args.domain].latent_dim
    variant = "intent-aware" if args.intent_weight > 0 or args.finetune_epochs > 0 or args.adapter_from else "plain"
    variant = "robust" if args.augment_copies else variant  # trained on noisy copies too
    suffix = {"plain": "_plain", "intent-aware": "", "robust": "_robust"}[variant]
    out = Path(args.out or f"runs/vae/{args.domain}{suffix}.pt")
    run_name = f"{args.domain}__{args.exp_name}_{variant}__{args.seed}__{int(time.time())}"

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.use_deterministic_algorithms(True)

    # data: the embeddings must match the corpus they claim to embed (bad input: one line, exit code 2)
    with bad_input_exits(args.debug):
        data = load_embeddings(embeddings_path(args.domain, args.embeddings_dir))
        corpus = load_corpus(args.domain, args.messages_dir, check_sizes=False)
        if data["content_hash"] != embedding_hash(corpus, data["sbert_model"]):
            raise InputError(
                f"the embeddings in {args.embeddings_dir} are stale for the corpus in {args.messages_dir}: "
                f"run `python gen_messages.py --domain {args.domain}` first"
            )
        source = load_checkpoint(args.adapter_from)[1] if args.adapter_from else None  # one of our VAE checkpoints
        if source is not None and (not source.get("sbert_adapter") or source["config"]["sbert_model"] != data["sbert_model"]):
            raise InputError(f"{args.adapter_from} has no adapter for SBERT model {data['sbert_model']!r}")
        if source is not None and source["config"].get("embedding_hash") != data["content_hash"]:
            raise InputError(f"{args.adapter_from} was fine-tuned on another corpus; fine-tune again")

        def held_out(config):  # the train phrasings kept from fine-tuning: (fraction, seed), or None
            return (config["validation_fraction"], config["seed"]) if config.get("validation_fraction", 0) > 0 else None

        if source is not None and held_out(vars(args)) != held_out(source["config"]):
            raise InputError(
                f"{args.adapter_from} held out {held_out(source['config']) or 'no'} train phrasings ((fraction, seed)) from "
                f"its fine-tuning, this run {held_out(vars(args)) or 'none'}: give the same --validation-fraction and --seed"
            )
    intents = list(INTENTS[args.domain])
    texts = [str(t) for t in data["texts"]]
    intent_ids = np.array([intents.index(i) for i in data["intents"]])
    train_mask = data["split"] == "train"
    # --validation-fraction: part of the train split held out of all training, to tune on (test stays unseen)
    validation_mask = np.zeros_like(train_mask)
    if args.validation_fraction > 0:
        rng = np.random.default_rng([args.seed, 65537])
        for k in range(len(intents)):
            members = np.flatnonzero(train_mask & (intent_ids == k))
            held = rng.choice(members, size=int(round(args.validation_fraction * len(members))), replace=False)
            validation_mask[held] = True
    fit_mask = train_mask & ~validation_mask  # what fine-tuning, the VAE and its normalisation see
    spelling = None
    if args.spelling_correction:  # every phrasing is read corrected, as MessageEncoder will read messages
        spelling = SpellingCorrector(vocabulary(texts[i] for i in np.flatnonzero(fit_mask)), known_words(data["sbert_model"]))
        raw_texts, texts = texts, [spelling.correct(text) for text in texts]
        print(f"spelling correction: {sum(a != b for a, b in zip(raw_texts, texts))} of {len(texts)} corpus phrasings changed")
    writer = SummaryWriter(f"runs/{run_name}")
    writer.add_text(
        "hyperparameters",
        "|param|value|\n|-|-|\n%s" % ("\n".join([f"|{key}|{value}|" for key, value in vars(args).items()])),
    )
    raw, adapter, n_finetune, adapter_source = torch.as_tensor(data["embeddings"]), None, 0, None
    baselines = {"sbert": data["embeddings"]}  # how well the frozen embeddings alone separate the intents
    if args.adapter_from:
        adapter = source["sbert_adapter"]
        sbert = load_adapted_sbert(data["sbert_model"], adapter)
        raw = torch.as_tensor(encode_texts(sbert, texts))  # (corrected, with --spelling-correction)
        baselines["adapted_sbert"] = raw.numpy()
        keys = (
            "finetune_epochs",
            "lora_rank",
            "lora_alpha",
            "finetune_lr",
            "finetune_batch_size",
            "finetune_temperature",
            "finetune_mirror",
            "augment_copies",
            "augment_consistency",
            "validation_fraction",
            "n_finetune_phrasings",
            "seed",
            "git_commit",
            "run_name",
        )
        adapter_source = {"checkpoint": args.adapter_from, **{k: source["config"].get(k) for k in keys}}
        n_finetune = source["config"].get("n_finetune_phrasings", 0)
        print(f"reusing the SBERT adapter of {args.adapter_from}")
    elif args.finetune_epochs > 0:
        pairs = finetune_phrasings(args, texts, intent_ids, fit_mask, intents)
        raw, adapter, sbert = finetune_sbert(args, data["sbert_model"], pairs, texts, writer, spelling and spelling.correct)
        baselines["adapted_sbert"] = raw.numpy()
        n_finetune = len(pairs)
    elif spelling is not None:  # the frozen SBERT's embeddings of the corrected phrasings
        raw = torch.as_tensor(encode_texts(load_sbert(data["sbert_model"]), texts))
    mean = raw[fit_mask].mean(0)
    std = raw[fit_mask].std(0) + 1e-6  # statistics of the train split only: test wording stays unseen
    x = (raw - mean) / std
    x_train, y_train = x[fit_mask], torch.as_tensor(intent_ids[fit_mask])
    if args.augment_copies or args.validation_fraction > 0:  # the SBERT the VAE reads, for the noisy phrasings
        sbert = sbert if adapter else load_sbert(data["sbert_model"])
    if args.augment_copies:  # noisy copies of the train phrasings, embedded once, beside the clean ones
        fit_pairs = [(texts[i], int(intent_ids[i])) for i in np.flatnonzero(fit_mask)]  # no mirror images here
        noisy = noisy_copies(args, fit_pairs, intents, 0, spelling and spelling.correct)
        x_noisy = (torch.as_tensor(encode_texts(sbert, [text for text, _ in noisy])) - mean) / std
        x_train = torch.cat([x_train, x_noisy])
        y_train = torch.cat([y_train, torch.tensor([k for _, k in noisy])])
    print(
        f"{args.domain}: {len(x_train)} train / {int((~train_mask).sum())} test phrasings, "
        f"{data['dim']}-d {data['sbert_model']} embeddings -> {args.latent_dim}-d latent ({variant} VAE)"
    )

    torch.manual_seed(args.seed)  # the VAE starts alike whether SBERT was fine-tuned in this run or not
    model = MessageVAE(data["dim"], args.latent_dim, args.hidden_sizes)
    intent_head = nn.Linear(args.latent_dim, len(intents))  # used only when --intent-weight > 0
    generator = torch.Generator().manual_seed(args.seed)

    def log_epoch(epoch, epoch_losses):
        for key, value in epoch_losses.items():
            writer.add_scalar(f"losses/{key}", value, epoch)
        if epoch % args.log_every == 0 or epoch == args.epochs:
            metrics, _ = evaluate(model, x, intent_ids, train_mask, mean, std, raw, {})  # baselines: once, at the end
            writer.add_scalar("charts/test_recon_cosine", metrics["test"]["recon_cosine"], epoch)
            writer.add_scalar("charts/test_intent_accuracy_centroid", metrics["latent_intent_accuracy_centroid"], epoch)
            writer.add_scalar("charts/test_intent_accuracy_logreg", metrics["latent_intent_accuracy_logreg"], epoch)
            elapsed = time.time() - start_time
            print(
                f"epoch {epoch:4d}/{args.epochs}  loss {epoch_losses['loss']:8.2f}  recon {epoch_losses['recon']:8.2f}  "
                f"kl {epoch_losses['kl']:6.2f}  intent {epoch_losses['intent']:.3f}  "
                f"test cos {metrics['test']['recon_cosine']:.3f}  "
                f"test acc {metrics['latent_intent_accuracy_centroid']:.3f}/{metrics['latent_intent_accuracy_logreg']:.3f}  "
                f"ETA {elapsed / epoch * (args.epochs - epoch):.0f}s",
                flush=True,
            )

    start_time = time.time()
    history = fit_vae(
        model,
        x_train,
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        beta=args.beta,
        generator=generator,
        # the plain VAE gets no labels at all (its intent loss would be weighted 0 anyway)
        intent_head=intent_head if args.intent_weight > 0 else None,
        labels=y_train if args.intent_weight > 0 else None,
        intent_weight=args.intent_weight,
        on_epoch=log_epoch,
    )
    writer.close()

    metrics, mu = evaluate(model, x, intent_ids, train_mask, mean, std, raw, baselines)
    if args.validation_fraction > 0:
        held_out_accuracy = validation_accuracy(
            args, model, sbert, texts, intent_ids, fit_mask, validation_mask, mean, std, spelling and spelling.correct
        )
        metrics["validation"] = held_out_accuracy
        print("validation (held-out train phrasings): " + ", ".join(f"{k} {v:.3f}" for k, v in metrics["validation"].items()))
    config = {
        **{key: list(value) if isinstance(value, tuple) else value for key, value in vars(args).items()},
        "variant": variant,
        "sbert_model": data["sbert_model"],
        "embedding_dim": int(data["dim"]),
        "normalisation": "per-dimension standardisation with train-split mean and std",
        "sbert_adapter": f"LoRA rank {(adapter_source or vars(args))['lora_rank']}" if adapter else None,
        "n_finetune_phrasings": n_finetune,
        "adapter_source": adapter_source,
        "intents": intents,
        "embedding_hash": data["content_hash"],
        "n_train": int(fit_mask.sum()),
        "n_validation": int(validation_mask.sum()),
        "n_noisy_copies_vae": int(len(x_train) - fit_mask.sum()),
        "spelling_words": spelling.words if spelling else None,
        "git_commit": COMMIT,
        "run_name": run_name,
    }
    save_checkpoint(out, model, mean, std, config, adapter)
    stride = max(1, len(history) // 100)
    report = {
        "domain": args.domain,
        "checkpoint": str(out),
        "variant": variant,
        "held_out_intent_accuracy_centroid": metrics["latent_intent_accuracy_centroid"],
        "held_out_intent_accuracy_logreg": metrics["latent_intent_accuracy_logreg"],
        "recon_cosine_train": metrics["train"]["recon_cosine"],
        "recon_cosine_test": metrics["test"]["recon_cosine"],
        **{key: value for key, value in metrics.items() if key not in ("train", "test")},
        "intent_order": intents,
        "vae_train_seconds": round(time.time() - start_time, 1),
        "wall_seconds": round(time.time() - script_start, 1),
        "config": config,
        "loss_history": history[::stride] + ([history[-1]] if (len(history) - 1) % stride else []),
    }
    metrics_path = out.with_name(f"{out.stem}_metrics.json")
    write_json_atomic(metrics_path, report)
    written = [out, metrics_path]
    if args.latent_dim == 2:
        plot_path = out.with_name(f"{out.stem}_latent.png")
        scatter_plot(
            plot_path,
            mu,
            intents,
            intent_ids,
            train_mask,
            f"{args.domain} {variant} VAE latent means (o train, x test = unseen wording)\n"
            f"held-out intent accuracy: centroid {report['held_out_intent_accuracy_centroid']:.3f}, "
            f"logreg {report['held_out_intent_accuracy_logreg']:.3f}",
        )
        written.append(plot_path)
    print(
        f"held-out intent accuracy (test split): nearest centroid {report['held_out_intent_accuracy_centroid']:.3f}, "
        f"logistic regression {report['held_out_intent_accuracy_logreg']:.3f}  "
        f"(frozen SBERT: {report['sbert_intent_accuracy_centroid']:.3f} / {report['sbert_intent_accuracy_logreg']:.3f}"
        + (
            f", fine-tuned SBERT: {report['adapted_sbert_intent_accuracy_centroid']:.3f} / "
            f"{report['adapted_sbert_intent_accuracy_logreg']:.3f}"
            if adapter
            else ""
        )
        + ")"
    )
    print(f"reconstruction cosine: train {report['recon_cosine_train']:.3f}, test {report['recon_cosine_test']:.3f}")
    print("wrote " + ", ".join(str(p) for p in written))
