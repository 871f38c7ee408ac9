"""Print the first fenced code block under the README heading 'Quick start'."""
import re
import sys

text = open(sys.argv[1], encoding="utf-8").read()
section = re.search(r"^##+ Quick start\s*$(.*?)(?=^##+ |\Z)", text, re.M | re.S)
if not section:
    sys.exit("README has no 'Quick start' section")
block = re.search(r"^```[^\n]*\n(.*?)^```", section.group(1), re.M | re.S)
if not block:
    sys.exit("'Quick start' has no code block")
print(block.group(1).rstrip())
