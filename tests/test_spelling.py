"""envs/spelling.py: the robust encoder's spelling correction (vae_train.py --spelling-correction)."""

from types import SimpleNamespace

from envs.spelling import KnownWords, SpellingCorrector, edit_distance, vocabulary

VOCAB = ["the", "left", "right", "side", "keep", "hot", "not", "zone", "danger", "dangerous", "gust", "slot", "lava"]
TOKENIZER = SimpleNamespace(get_vocab=lambda: {**{w: i for i, w in enumerate(VOCAB)}, "##s": 99, "[UNK]": 100, "Left": 101})
KNOWN = KnownWords(TOKENIZER)


def test_edit_distance_counts_an_adjacent_swap_as_one_edit():
    assert edit_distance("lfet", "left") == 1 and edit_distance("left", "left") == 0
    assert edit_distance("rigth", "right") == 1 and edit_distance("lef", "left") == 1
    assert edit_distance("dangr", "danger") == 1 and edit_distance("kep", "left") == 3


def test_known_words_are_the_tokenizers_whole_words_and_their_common_endings():
    assert "left" in KNOWN and "gusts" in KNOWN and "slotting" in KNOWN and "dangers" in KNOWN
    assert "lfet" not in KNOWN and "##s" not in KNOWN and "Left" not in KNOWN and "lefft" not in KNOWN


def test_misspelt_words_become_the_nearest_train_word_and_known_words_stay():
    corpus = ["keep right, the left side is hot", "danger zone on the left", "lefft is dangerous", "lava on the left"]
    words = vocabulary(corpus)
    assert words[:2] == ["left", "the"], "the most frequent first"
    correct = SpellingCorrector(words, KNOWN).correct
    assert correct("Kep rigth, teh lfet sdie is hto!") == "keep right, the left side is hot!"
    assert correct("LEFT is hot") == "LEFT is hot", "a known word keeps its case"
    assert correct("dangreous zoen") == "dangerous zone"
    # words the tokenizer knows are read as written, even one letter from a train word (not -> hot)
    assert correct("not the left") == "not the left"
    # the corpus's own misspellings are not corrected to: "lefft" is read as "left"
    assert "lefft" not in SpellingCorrector(words, KNOWN).words and correct("lefft") == "left"
    # beyond the distance allowed for its length a word stays as it is: 4 letters, 2 edits
    assert correct("lxfx") == "lxfx" and correct("qqqqqqq") == "qqqqqqq"
    # accents are ignored in the lookup; other scripts and very long words are left alone
    assert correct("Lava à gauche") == "Lava à gauche" and correct("lává lfet") == "lává left"
    assert correct("左边 lfet") == "左边 left" and correct("l" + "e" * 30 + "ft") == "l" + "e" * 30 + "ft"


def test_a_tie_goes_to_the_more_frequent_word():
    # "lot" is one edit from both "hot" and "not"; "not" is the more frequent in the corpus
    correct = SpellingCorrector(vocabulary(["not this", "not that", "hot"]), KNOWN).correct
    assert correct("lot") == "not"
    correct = SpellingCorrector(vocabulary(["hot this", "hot that", "not"]), KNOWN).correct
    assert correct("lot") == "hot"
