# Convenience wrappers around tasks.py (which needs only Python 3.11 and pip).
PY ?= python3

.PHONY: demo test bench clean

demo:
	$(PY) tasks.py demo

test:
	$(PY) tasks.py test

bench:
	$(PY) tasks.py bench

clean:
	rm -rf .venv out
