//! Lexer and parser of effect formulas: numbers, names, calls, `+ - * / ^` and parentheses,
//! every node carrying its byte offset so that errors point at the text.

use super::ExprError;

/// Syntax tree of a formula, before the type check of [`super::check`].
#[derive(Debug, Clone, PartialEq)]
pub enum Ast {
    Num(f64),
    Name(String),
    Neg(Box<Node>),
    Bin(char, Box<Node>, Box<Node>),
    Call(String, Vec<Node>),
}

/// A syntax node and its byte offset in the formula.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    pub ast: Ast,
    pub pos: usize,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(char),
}

fn lex(src: &str) -> Result<Vec<(Tok, usize)>, ExprError> {
    let b = src.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i] as char;
        if c.is_ascii_whitespace() {
            i += 1;
        } else if c.is_ascii_digit() || (c == '.' && i + 1 < b.len() && b[i + 1].is_ascii_digit()) {
            let s = i;
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
                i += 1;
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let v: f64 = src[s..i]
                .parse()
                .map_err(|_| ExprError::at(src, s, format!("bad number '{}'", &src[s..i])))?;
            out.push((Tok::Num(v), s));
        } else if c.is_ascii_alphabetic() || c == '_' {
            let s = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            out.push((Tok::Name(src[s..i].to_string()), s));
        } else if "+-*/^(),".contains(c) {
            out.push((Tok::Op(c), i));
            i += 1;
        } else {
            let ch = src[i..].chars().next().unwrap_or('?');
            return Err(ExprError::at(
                src,
                i,
                format!("unexpected character '{ch}'"),
            ));
        }
    }
    Ok(out)
}

struct Parser<'s> {
    src: &'s str,
    toks: Vec<(Tok, usize)>,
    i: usize,
}

impl Parser<'_> {
    fn pos(&self) -> usize {
        self.toks.get(self.i).map(|t| t.1).unwrap_or(self.src.len())
    }
    fn err(&self, msg: impl Into<String>) -> ExprError {
        ExprError::at(self.src, self.pos(), msg.into())
    }
    fn peek_op(&self) -> Option<char> {
        match self.toks.get(self.i) {
            Some((Tok::Op(c), _)) => Some(*c),
            _ => None,
        }
    }
    fn expect(&mut self, c: char) -> Result<(), ExprError> {
        if self.peek_op() == Some(c) {
            self.i += 1;
            Ok(())
        } else {
            Err(self.err(format!("expected '{c}'")))
        }
    }
    fn sum(&mut self) -> Result<Node, ExprError> {
        let mut a = self.product()?;
        while let Some(c @ ('+' | '-')) = self.peek_op() {
            let pos = a.pos; // errors point at the start of the sub-expression
            self.i += 1;
            let b = self.product()?;
            a = Node {
                ast: Ast::Bin(c, Box::new(a), Box::new(b)),
                pos,
            };
        }
        Ok(a)
    }
    fn product(&mut self) -> Result<Node, ExprError> {
        let mut a = self.unary()?;
        while let Some(c @ ('*' | '/')) = self.peek_op() {
            let pos = a.pos;
            self.i += 1;
            let b = self.unary()?;
            a = Node {
                ast: Ast::Bin(c, Box::new(a), Box::new(b)),
                pos,
            };
        }
        Ok(a)
    }
    fn unary(&mut self) -> Result<Node, ExprError> {
        match self.peek_op() {
            Some('-') => {
                let pos = self.pos();
                self.i += 1;
                let a = self.unary()?;
                Ok(Node {
                    ast: Ast::Neg(Box::new(a)),
                    pos,
                })
            }
            Some('+') => {
                self.i += 1;
                self.unary()
            }
            _ => self.power(),
        }
    }
    fn power(&mut self) -> Result<Node, ExprError> {
        let a = self.atom()?;
        if self.peek_op() == Some('^') {
            let pos = a.pos;
            self.i += 1;
            let b = self.unary()?; // right-associative, binds tighter than unary minus on the left
            return Ok(Node {
                ast: Ast::Bin('^', Box::new(a), Box::new(b)),
                pos,
            });
        }
        Ok(a)
    }
    fn atom(&mut self) -> Result<Node, ExprError> {
        let pos = self.pos();
        match self.toks.get(self.i).cloned() {
            Some((Tok::Num(v), _)) => {
                self.i += 1;
                Ok(Node {
                    ast: Ast::Num(v),
                    pos,
                })
            }
            Some((Tok::Name(n), _)) => {
                self.i += 1;
                if self.peek_op() == Some('(') {
                    self.i += 1;
                    let mut args = Vec::new();
                    if self.peek_op() != Some(')') {
                        loop {
                            args.push(self.sum()?);
                            if self.peek_op() == Some(',') {
                                self.i += 1;
                            } else {
                                break;
                            }
                        }
                    }
                    self.expect(')')?;
                    Ok(Node {
                        ast: Ast::Call(n, args),
                        pos,
                    })
                } else {
                    Ok(Node {
                        ast: Ast::Name(n),
                        pos,
                    })
                }
            }
            Some((Tok::Op('('), _)) => {
                self.i += 1;
                let a = self.sum()?;
                self.expect(')')?;
                Ok(a)
            }
            Some((Tok::Op(c), _)) => Err(self.err(format!("unexpected '{c}'"))),
            None => Err(self.err("unexpected end of formula")),
        }
    }
}

/// Parse a formula into its syntax tree.
pub fn parse(src: &str) -> Result<Node, ExprError> {
    let toks = lex(src)?;
    let mut p = Parser { src, toks, i: 0 };
    let n = p.sum()?;
    if p.i < p.toks.len() {
        return Err(p.err("unexpected text after the formula"));
    }
    Ok(n)
}
