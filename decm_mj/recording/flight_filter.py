"""A flight filter (``--where``): one boolean expression over a table's columns, checked.

:func:`parse_filter` reads the user's text with its own tokenizer and recursive-descent
parser and admits only:

- the table's column names, bare (``status``, ``certificate.held``: a dotted name is one
  column when the table has it) or double-quoted (``"start_state.0"``);
- literals: numbers (``3``, ``0.5``, ``1e-3``), strings in single quotes (``'crashed'``,
  ``''`` for a quote inside), ``TRUE``, ``FALSE``, ``NULL``;
- operators: ``= == != <> < <= > >=``, ``+ - * / %``, ``||`` (string concatenation),
  ``AND OR NOT``, ``IS [NOT] NULL``, ``[NOT] IN (v, ...)``, ``[NOT] BETWEEN a AND b``,
  ``[NOT] LIKE`` / ``ILIKE``, parentheses;
- the scalar functions of :data:`ALLOWED_FUNCTIONS` (``abs(x)``, ``isnan(x)``, ...).

Anything else (a second statement after ``;``, a comment, a subquery, a table function such
as ``read_text``, ``COPY``, a cast, an unknown column or function) is refused with a
:class:`FilterError` (a ValueError) whose one-line message names the token and its place.
The accepted expression is rendered again from the parse tree (identifiers always quoted,
literals re-quoted), so the SQL that reaches DuckDB is exactly what was checked; the
connection that runs it has DuckDB's external access off and its configuration locked
(:mod:`decm_mj.recording.series`).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from dataclasses import dataclass

#: Scalar functions a filter may call: {name: (least, most) arguments; most None = any}.
ALLOWED_FUNCTIONS: dict[str, tuple[int, int | None]] = {
    "abs": (1, 1), "ceil": (1, 1), "floor": (1, 1), "round": (1, 2), "sqrt": (1, 1),
    "isnan": (1, 1), "isinf": (1, 1), "isfinite": (1, 1), "lower": (1, 1), "upper": (1, 1),
    "length": (1, 1), "coalesce": (1, None), "least": (1, None), "greatest": (1, None),
}
#: Longest filter text accepted (characters) and deepest nesting of parentheses.
MAX_FILTER_CHARS = 10_000
MAX_DEPTH = 64
_KEYWORDS = {"and", "or", "not", "is", "null", "in", "between", "like", "ilike", "true",
             "false"}
#: SQL words that start a statement, a subquery, a cast or a table: never in a filter.
_REFUSED_WORDS = {"select", "from", "where", "with", "union", "except", "intersect", "copy",
                  "attach", "detach", "install", "load", "pragma", "set", "reset", "create",
                  "drop", "alter", "insert", "update", "delete", "into", "values", "table",
                  "call", "export", "import", "exists", "cast", "try_cast", "case", "when",
                  "then", "else", "end", "over", "lambda", "describe", "show", "summarize",
                  "use", "begin", "commit", "rollback", "checkpoint", "vacuum", "execute",
                  "prepare"}
_COMPARISONS = {"=": "=", "==": "=", "!=": "<>", "<>": "<>", "<": "<", "<=": "<=", ">": ">",
                ">=": ">="}
_TOKEN = re.compile(r"""
    (?P<space>\s+)
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<string>'(?:[^']|'')*')
  | (?P<comment>--|/\*)
  | (?P<quoted>"(?:[^"]|"")+")
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z0-9_]+)*)
  | (?P<op><=|>=|<>|!=|==|\|\||[=<>+\-*/%(),])
""", re.VERBOSE)


class FilterError(ValueError):
    """A flight filter that is not one boolean expression over the table's columns."""


@dataclass(frozen=True)
class _Token:
    kind: str  # number, string, column, name, keyword, op, end
    text: str  # as written
    value: str  # number: as written; string: unquoted; column: the name; keyword: lower
    at: int  # character offset in the filter


def _describe(tok: _Token) -> str:
    if tok.kind == "end":
        return "the end of the filter"
    return f"{tok.text!r} at character {tok.at + 1}"


def _unexpected(tok: _Token) -> FilterError:
    if tok.kind == "end":
        return FilterError("the filter ends too early")
    return FilterError(f"unexpected {_describe(tok)}")


def _tokens(text: str, columns: Sequence[str]) -> list[_Token]:
    known = set(columns)
    out, i = [], 0
    while i < len(text):
        m = _TOKEN.match(text, i)
        if m is None or m.lastgroup == "comment":
            what = f"a comment {m.group()!r}" if m is not None else repr(text[i])
            raise FilterError(f"{what} at character {i + 1} is not allowed (one boolean "
                              "expression over the table's columns: no ';', comments, "
                              "quotes other than 'string' and \"column\")")
        kind, raw = m.lastgroup, m.group()
        if kind == "number" and m.end() < len(text) and (text[m.end()].isalpha()
                                                         or text[m.end()] == "_"):
            raise FilterError(f"bad number {text[i:m.end() + 1]!r} at character {i + 1}")
        if kind == "string":
            out.append(_Token("string", raw, raw[1:-1].replace("''", "'"), i))
        elif kind == "quoted":
            name = raw[1:-1].replace('""', '"')
            if name not in known:
                raise FilterError(f"unknown column {raw} at character {i + 1}"
                                  f"{_suggest(name, columns)}")
            out.append(_Token("column", raw, name, i))
        elif kind == "name":
            low = raw.lower()
            if low in _KEYWORDS:  # a column named like a keyword: write it "quoted"
                out.append(_Token("keyword", raw, low, i))
            elif raw in known:
                out.append(_Token("column", raw, raw, i))
            else:
                out.append(_Token("name", raw, raw, i))
        elif kind != "space":
            out.append(_Token(kind, raw, raw, i))
        i = m.end()
    out.append(_Token("end", "", "", len(text)))
    return out


def _suggest(name: str, columns: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(columns), n=3, cutoff=0.6)
    if close:
        return f"; did you mean {', '.join(close)}?"
    return f"; the table has {len(columns)} columns (e.g. {', '.join(list(columns)[:6])})"


def _quote_name(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


class _Parser:
    """Recursive descent over the tokens; each method returns (SQL text, is a condition)."""

    def __init__(self, tokens: list[_Token], columns: Sequence[str],
                 boolean_columns: frozenset[str]) -> None:
        self.tokens, self.columns, self.i, self.depth = tokens, columns, 0, 0
        self.boolean_columns = boolean_columns

    @property
    def tok(self) -> _Token:
        return self.tokens[self.i]

    def _is(self, kind: str, *values: str) -> bool:
        t = self.tok
        return t.kind == kind and (not values or t.value in values)

    def _take(self) -> _Token:
        t = self.tok
        self.i += 1
        return t

    def _expect(self, kind: str, value: str, what: str) -> None:
        if not self._is(kind, value):
            raise FilterError(f"expected {what}, found {_describe(self.tok)}")
        self.i += 1

    def _nested(self):
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise FilterError(f"the filter nests deeper than {MAX_DEPTH} levels at "
                              f"{_describe(self.tok)}")

    def parse(self) -> str:
        sql, condition = self.or_()
        if not self._is("end"):
            raise FilterError(f"unexpected {_describe(self.tok)} (one boolean expression "
                              "over the table's columns, nothing after it)")
        if not condition:
            raise FilterError("the filter is a value, not a condition (compare it: "
                              "e.g. seed < 3)")
        return sql

    def or_(self):
        sql, cond = self.and_()
        while self._is("keyword", "or"):
            self._take()
            right, _ = self.and_()
            sql, cond = f"{sql} OR {right}", True
        return sql, cond

    def and_(self):
        sql, cond = self.not_()
        while self._is("keyword", "and"):
            self._take()
            right, _ = self.not_()
            sql, cond = f"{sql} AND {right}", True
        return sql, cond

    def not_(self):
        if self._is("keyword", "not"):
            self._take()
            self._nested()
            inner, _ = self.not_()
            self.depth -= 1
            return f"NOT {inner}", True
        return self.predicate()

    def predicate(self):
        left, cond = self.additive()
        if self._is("op") and self.tok.value in _COMPARISONS:
            op = _COMPARISONS[self._take().value]
            right, _ = self.additive()
            return f"{left} {op} {right}", True
        if self._is("keyword", "is"):
            self._take()
            negate = self._is("keyword", "not")
            if negate:
                self._take()
            self._expect("keyword", "null", "NULL after IS / IS NOT")
            return f"{left} IS {'NOT ' if negate else ''}NULL", True
        negate = False
        if self._is("keyword", "not"):
            self._take()
            negate = True
            if not self._is("keyword", "in", "between", "like", "ilike"):
                raise FilterError(f"expected IN, BETWEEN or LIKE after NOT, found "
                                  f"{_describe(self.tok)}")
        prefix = "NOT " if negate else ""
        if self._is("keyword", "in"):
            self._take()
            self._expect("op", "(", "'(' after IN")
            items = [self.additive()[0]]
            while self._is("op", ","):
                self._take()
                items.append(self.additive()[0])
            self._expect("op", ")", "')' closing the IN list")
            return f"{left} {prefix}IN ({', '.join(items)})", True
        if self._is("keyword", "between"):
            self._take()
            lo, _ = self.additive()
            self._expect("keyword", "and", "AND in BETWEEN lo AND hi")
            hi, _ = self.additive()
            return f"{left} {prefix}BETWEEN {lo} AND {hi}", True
        if self._is("keyword", "like", "ilike"):
            op = self._take().value.upper()
            pattern, _ = self.additive()
            return f"{left} {prefix}{op} {pattern}", True
        return left, cond

    def additive(self):
        sql, cond = self.multiplicative()
        while self._is("op", "+", "-", "||"):
            op = self._take().value
            right, _ = self.multiplicative()
            sql, cond = f"{sql} {op} {right}", False
        return sql, cond

    def multiplicative(self):
        sql, cond = self.unary()
        while self._is("op", "*", "/", "%"):
            op = self._take().value
            right, _ = self.unary()
            sql, cond = f"{sql} {op} {right}", False
        return sql, cond

    def unary(self):
        if self._is("op", "-", "+"):
            op = self._take().value
            self._nested()
            inner, _ = self.unary()
            self.depth -= 1
            # parenthesized: "- -1" must never render as "--1", a comment to DuckDB
            return f"({op}{inner})", False
        return self.primary()

    def primary(self):
        t = self.tok
        if t.kind == "number":
            self._take()
            return t.value, False
        if t.kind == "string":
            self._take()
            return "'" + t.value.replace("'", "''") + "'", False
        if t.kind == "keyword" and t.value in ("true", "false", "null"):
            self._take()
            return t.value.upper(), t.value != "null"
        if t.kind == "column":
            self._take()
            # a boolean column (certificate.held, collided) is a condition on its own
            return _quote_name(t.value), t.value in self.boolean_columns
        if t.kind == "name":
            self._take()
            name = t.value.lower()
            if name in _REFUSED_WORDS:
                raise FilterError(f"SQL keyword {t.text!r} at character {t.at + 1} is not "
                                  "allowed (a filter has no statements, subqueries or casts)")
            if not self._is("op", "("):
                raise FilterError(f"unknown column {t.text!r} at character {t.at + 1}"
                                  f"{_suggest(t.text, self.columns)}")
            if name not in ALLOWED_FUNCTIONS:
                raise FilterError(f"function {t.text!r} at character {t.at + 1} is not "
                                  f"allowed; allowed: {', '.join(sorted(ALLOWED_FUNCTIONS))}")
            return self.call(t, name)
        if self._is("op", "("):
            self._take()
            self._nested()
            inner, cond = self.or_()
            self.depth -= 1
            self._expect("op", ")", "')'")
            return f"({inner})", cond
        raise _unexpected(t)

    def call(self, t: _Token, name: str):
        self._take()  # (
        self._nested()
        args = []
        if not self._is("op", ")"):
            args.append(self.or_()[0])
            while self._is("op", ","):
                self._take()
                args.append(self.or_()[0])
        self._expect("op", ")", f"')' closing {t.text}(")
        self.depth -= 1
        least, most = ALLOWED_FUNCTIONS[name]
        if len(args) < least or (most is not None and len(args) > most):
            count = str(least) if least == most else (f"{least} or more" if most is None
                                                      else f"{least} to {most}")
            raise FilterError(f"{t.text}() at character {t.at + 1} takes {count} "
                              f"argument(s), got {len(args)}")
        # a function of booleans (coalesce, least) may be a condition: DuckDB checks the type
        return f"{name}({', '.join(args)})", True


def parse_filter(text: str, columns: Sequence[str], boolean_columns=()) -> str:
    """The filter ``text`` checked against ``columns`` (the names of the table's columns;
    ``boolean_columns`` those that hold booleans, each a condition on its own) and rendered
    as the SQL condition that runs (see the module docstring); FilterError naming the first
    bad token."""
    if not isinstance(text, str):
        raise FilterError(f"a filter is a string, got {text!r}")
    if len(text) > MAX_FILTER_CHARS:
        raise FilterError(f"the filter has {len(text)} characters, more than "
                          f"{MAX_FILTER_CHARS}")
    tokens = _tokens(text, columns)
    if len(tokens) == 1:
        raise FilterError("the filter is empty")
    return _Parser(tokens, columns, frozenset(boolean_columns)).parse()


__all__ = ["ALLOWED_FUNCTIONS", "MAX_DEPTH", "MAX_FILTER_CHARS", "FilterError",
           "parse_filter"]
