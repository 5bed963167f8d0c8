//! Turbo PMAC error codes (`ERR001` … `ERR022`), as reported after BELL in a
//! text reply (with I6=1) and in a WRITEBUFFER status.

use std::fmt;

macro_rules! pmac_errors {
    ($($name:ident = $num:literal, $meaning:literal;)*) => {
        /// A Turbo PMAC error code. Numbers outside 1–22 are kept in [`PmacError::Other`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum PmacError {
            $(#[doc = $meaning] $name,)*
            /// A number this crate does not know, kept as reported.
            Other(u16),
        }

        impl PmacError {
            /// The error for a number as reported by the controller.
            pub fn from_number(number: u16) -> Self {
                match number {
                    $($num => Self::$name,)*
                    other => Self::Other(other),
                }
            }

            /// The number as the controller reports it (`ERR003` → 3).
            pub fn number(self) -> u16 {
                match self {
                    $(Self::$name => $num,)*
                    Self::Other(number) => number,
                }
            }

            /// What the code means, from the Turbo PMAC manual.
            pub fn meaning(self) -> &'static str {
                match self {
                    $(Self::$name => $meaning,)*
                    Self::Other(_) => "error code not known to this client",
                }
            }
        }
    };
}

pmac_errors! {
    NotAllowedDuringProgram = 1, "command not allowed during program execution";
    Password = 2, "password error";
    DataOrUnrecognizedCommand = 3, "data error or unrecognized command";
    IllegalCharacter = 4, "illegal character (>127 ASCII, or serial parity/framing)";
    BufferNotOpen = 5, "command not allowed unless buffer is open";
    NoRoomInBuffer = 6, "no room in buffer";
    BufferInUse = 7, "buffer already in use";
    MacroAuxiliary = 8, "MACRO auxiliary communications error";
    ProgramStructure = 9, "program structural error";
    BothOvertravelLimits = 10, "both overtravel limits set for a motor in the C.S.";
    PreviousMoveNotCompleted = 11, "previous move not completed";
    MotorOpenLoop = 12, "a motor in the C.S. is open-loop";
    MotorNotActivated = 13, "a motor in the C.S. is not activated";
    NoMotorsInCs = 14, "no motors in the C.S.";
    NoValidProgramBuffer = 15, "not pointing to a valid program buffer";
    ImproperProgram = 16, "running an improperly structured program";
    ResumeOutOfPosition = 17, "resume after H/Q with motors out of stopped position";
    PhaseReference = 18, "phase reference / move during phase reference / enable with phase clock error";
    PositionChangeWithCcBuffer = 19, "illegal position-change command while moves are stored in CCBUFFER";
    FsaveIncompatibleFlash = 20, "FSAVE on incompatible flash";
    FsaveClearingFlash = 21, "FSAVE while clearing old flash sector";
    FreadBadFlash = 22, "FREAD but flash is bad";
}

impl fmt::Display for PmacError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ERR{:03}: {}", self.number(), self.meaning())
    }
}

impl std::error::Error for PmacError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_and_unknown_ones_are_kept() {
        for number in 0..=1000u16 {
            assert_eq!(PmacError::from_number(number).number(), number);
        }
        assert_eq!(
            PmacError::from_number(3),
            PmacError::DataOrUnrecognizedCommand
        );
        assert_eq!(PmacError::from_number(22), PmacError::FreadBadFlash);
        assert_eq!(PmacError::from_number(23), PmacError::Other(23));
        assert_eq!(PmacError::from_number(0), PmacError::Other(0));
    }

    #[test]
    fn display_names_code_and_meaning() {
        assert_eq!(
            PmacError::DataOrUnrecognizedCommand.to_string(),
            "ERR003: data error or unrecognized command"
        );
        assert_eq!(
            PmacError::Other(99).to_string(),
            "ERR099: error code not known to this client"
        );
    }
}
