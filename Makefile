# Convenience wrappers around tasks.py (which needs only Python 3.11 and pip).
PY ?= python3

.PHONY: demo lint test bench clean

demo:
	$(PY) tasks.py demo

lint:
	$(PY) tasks.py lint

test:
	$(PY) tasks.py test

bench:
	$(PY) tasks.py bench

clean:
	rm -rf .venv out
