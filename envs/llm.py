"""A chat-completions call to any OpenAI-compatible endpoint (a local vLLM / llama.cpp / Ollama server, or a hosted
API): gen_messages.py asks it for phrasings, robustness.py times one call per message against the encoders."""

import json
import os
import time
import urllib.error
import urllib.request
from dataclasses import dataclass


@dataclass
class Endpoint:
    """Where to ask and how patiently; gen_messages.py's Args has the same fields, with these defaults."""

    base_url: str  # the API root, e.g. http://localhost:8000/v1 (/chat/completions is appended)
    model: str  # the model name sent to the endpoint
    api_key_env: str = "OPENAI_API_KEY"  # the environment variable holding the API key (unset: no Authorization)
    temperature: float = 1.0
    max_retries: int = 5  # retries of one request after an error or a time-out
    retry_backoff: float = 2.0  # seconds before the first retry; doubled after each
    timeout: float = 60.0  # seconds to wait for one reply


RETRY_HTTP_CODES = {408, 409, 425, 429, 500, 502, 503, 504}


def chat_completion(args, messages: list[dict]) -> str:
    """The text of one chat-completions reply from the endpoint ``args`` describes (an ``Endpoint``, or
    gen_messages.py's Args), retrying with exponential backoff on errors and time-outs."""
    url = args.base_url.rstrip("/") + "/chat/completions"
    payload = json.dumps({"model": args.model, "messages": messages, "temperature": args.temperature}).encode()
    headers = {"Content-Type": "application/json"}
    if os.environ.get(args.api_key_env):
        headers["Authorization"] = f"Bearer {os.environ[args.api_key_env]}"
    for attempt in range(args.max_retries + 1):
        delay = args.retry_backoff * 2**attempt
        try:
            request = urllib.request.Request(url, data=payload, headers=headers, method="POST")
            with urllib.request.urlopen(request, timeout=args.timeout) as response:
                body = json.loads(response.read().decode("utf-8"))
            content = body["choices"][0]["message"]["content"]
            if not isinstance(content, str):
                raise TypeError("message content is not a string")
            return content
        except urllib.error.HTTPError as exc:
            detail = exc.read().decode("utf-8", "replace")[:300]
            if exc.code not in RETRY_HTTP_CODES:  # a bad key, model name or URL does not get better by retrying
                raise RuntimeError(f"{url} answered HTTP {exc.code}: {detail}") from exc
            error = f"HTTP {exc.code}"
            retry_after = exc.headers.get("Retry-After", "") if exc.headers else ""
            if retry_after.replace(".", "", 1).isdigit():
                delay = max(delay, float(retry_after))
        except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as exc:
            error = f"{type(exc).__name__}: {getattr(exc, 'reason', exc)}"
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, IndexError, TypeError) as exc:
            error = f"malformed reply ({type(exc).__name__}: {exc})"
        if attempt == args.max_retries:
            raise RuntimeError(f"{url}: gave up after {attempt + 1} attempts, last error: {error}")
        print(f"    {error}; retry {attempt + 1}/{args.max_retries} in {delay:.1f}s", flush=True)
        time.sleep(delay)
    raise AssertionError("unreachable")
