//! The wire side of the operator's acknowledged commands: a request as the core's
//! [`OperatorCommand`], the core's [`OperatorAnswer`] as the reply (pure).

use polyknee_common::msg::{OperatorReply, OperatorRequest, operator_command, operator_outcome};
use polyknee_runtime::operator::Answer;

use crate::supervise::{OperatorAnswer, OperatorCommand, SupervisorCore};

/// The command a request carries (`None`: a command this supervisor does not know).
pub(crate) fn command_of(r: &OperatorRequest) -> Option<OperatorCommand> {
    match r.command {
        operator_command::ARM => Some(OperatorCommand::Arm),
        operator_command::DISARM => Some(OperatorCommand::Disarm),
        operator_command::STOP => Some(OperatorCommand::Stop { pid: r.pid }),
        _ => None,
    }
}

/// The reply to the core's answer: a stop is held for its final answer.
pub(crate) fn reply_of(a: OperatorAnswer) -> Answer {
    match a {
        OperatorAnswer::Done(t) => Answer::Final(OperatorReply::new(operator_outcome::DONE, &t)),
        OperatorAnswer::Refused(t) => {
            Answer::Final(OperatorReply::new(operator_outcome::REFUSED, &t))
        }
        OperatorAnswer::Stopping(t) => {
            Answer::Hold(OperatorReply::new(operator_outcome::ACCEPTED, &t))
        }
    }
}

/// The core's answer to request `r` at `now_ns`, as the reply.
pub(crate) fn answer(core: &mut SupervisorCore, now_ns: u64, r: OperatorRequest) -> Answer {
    match command_of(&r) {
        Some(cmd) => reply_of(core.handle_operator(now_ns, cmd)),
        None => Answer::Final(OperatorReply::new(
            operator_outcome::REFUSED,
            &format!(
                "unknown operator command {}: the asker is newer than this supervisor; use the `polyknee` of the running graph",
                r.command
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_map_to_commands_and_answers_to_replies() {
        let req = |command, pid| OperatorRequest { command, pid };
        assert_eq!(
            command_of(&req(operator_command::ARM, 0)),
            Some(OperatorCommand::Arm)
        );
        assert_eq!(
            command_of(&req(operator_command::STOP, 7)),
            Some(OperatorCommand::Stop { pid: 7 })
        );
        assert_eq!(command_of(&req(99, 0)), None);
        let Answer::Hold(r) = reply_of(OperatorAnswer::Stopping("stop accepted".into())) else {
            panic!("a stop is held for its final answer");
        };
        assert_eq!(
            (r.outcome, r.text()),
            (operator_outcome::ACCEPTED, "stop accepted")
        );
        let Answer::Final(r) = reply_of(OperatorAnswer::Refused("motor is down".into())) else {
            panic!("a refusal is final");
        };
        assert_eq!(r.outcome, operator_outcome::REFUSED);
    }
}
