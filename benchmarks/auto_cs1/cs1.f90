!----------------------------------------------------------------------
!   cs1: the crossing-sliding curve cs1 of the vibration-driven system
!   (Li & Jiang 2018) as an AUTO-07p boundary value problem.
!
!   AUTO has no hybrid segments, so the E4 orbit (stick, forward slip,
!   backward slip) is written as AUTO users write multi-segment orbits:
!   the three segments share tau in [0, 1], each with its own copy of the
!   state (v, t), and the durations T1..T3 are parameters.
!     U(1:2) stick    (v, t): dv/dtau = 0,                 dt/dtau = T1
!     U(3:4) forward  (v, t): dv/dtau = T2 (sin t - eps fn), dt/dtau = T2
!     U(5:6) backward (v, t): dv/dtau = T3 (sin t + eps fn), dt/dtau = T3
!   fn = 1 + alpha sin(t + phi).
!   PAR(1) eps, PAR(2) phi, PAR(3) alpha (fixed), PAR(4:6) T1..T3.
!   Boundary conditions: each segment ends on its event, the links, the
!   closing shift of t by 2 pi, and the crossing-sliding condition
!   h_b = sin t + eps fn = 0 at the start of the backward slip.
!   Derivatives are given (JAC = 1 in c.cs1); JAC = 0 uses differences.
!----------------------------------------------------------------------

SUBROUTINE FUNC(NDIM,U,ICP,PAR,IJAC,F,DFDU,DFDP)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, IJAC, ICP(*)
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(OUT) :: F(NDIM)
  DOUBLE PRECISION, INTENT(INOUT) :: DFDU(NDIM,NDIM), DFDP(NDIM,*)
  DOUBLE PRECISION eps, phi, a, fn2, fn3, g2, g3

  eps = PAR(1); phi = PAR(2); a = PAR(3)
  fn2 = 1 + a*SIN(U(4) + phi)
  fn3 = 1 + a*SIN(U(6) + phi)
  g2 = SIN(U(4)) - eps*fn2
  g3 = SIN(U(6)) + eps*fn3
  F(1) = 0; F(2) = PAR(4)
  F(3) = PAR(5)*g2; F(4) = PAR(5)
  F(5) = PAR(6)*g3; F(6) = PAR(6)
  IF (IJAC == 0) RETURN

  DFDU(:, :) = 0
  DFDU(3, 4) = PAR(5)*(COS(U(4)) - eps*a*COS(U(4) + phi))
  DFDU(5, 6) = PAR(6)*(COS(U(6)) + eps*a*COS(U(6) + phi))
  IF (IJAC == 1) RETURN

  DFDP(:, 1:6) = 0
  DFDP(3, 1) = -PAR(5)*fn2
  DFDP(5, 1) = PAR(6)*fn3
  DFDP(3, 2) = -PAR(5)*eps*a*COS(U(4) + phi)
  DFDP(5, 2) = PAR(6)*eps*a*COS(U(6) + phi)
  DFDP(3, 3) = -PAR(5)*eps*SIN(U(4) + phi)
  DFDP(5, 3) = PAR(6)*eps*SIN(U(6) + phi)
  DFDP(2, 4) = 1
  DFDP(3, 5) = g2; DFDP(4, 5) = 1
  DFDP(5, 6) = g3; DFDP(6, 6) = 1
END SUBROUTINE FUNC

SUBROUTINE BCND(NDIM,PAR,ICP,NBC,U0,U1,FB,IJAC,DBC)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), NBC, IJAC
  DOUBLE PRECISION, INTENT(IN) :: PAR(*), U0(NDIM), U1(NDIM)
  DOUBLE PRECISION, INTENT(OUT) :: FB(NBC)
  DOUBLE PRECISION, INTENT(INOUT) :: DBC(NBC,*)
  DOUBLE PRECISION eps, phi, a, pi

  pi = 4*ATAN(1.d0)
  eps = PAR(1); phi = PAR(2); a = PAR(3)
  FB(1) = SIN(U1(2)) - eps*(1 + a*SIN(U1(2) + phi))   ! stick ends on h_f = 0
  FB(2) = U0(3) - U1(1)                                ! stick -> forward
  FB(3) = U0(4) - U1(2)
  FB(4) = U1(3)                                        ! forward ends on v = 0
  FB(5) = U0(5) - U1(3)                                ! forward -> backward
  FB(6) = U0(6) - U1(4)
  FB(7) = U1(5)                                        ! backward ends on v = 0
  FB(8) = U0(1) - U1(5)                                ! backward -> stick, t - 2 pi
  FB(9) = U0(2) - (U1(6) - 2*pi)
  FB(10) = SIN(U0(6)) + eps*(1 + a*SIN(U0(6) + phi))  ! crossing sliding: h_b = 0
  IF (IJAC == 0) RETURN

  ! columns: U0(1:6), U1(1:6), then PAR(1:6)
  DBC(1:NBC, 1:2*NDIM) = 0
  DBC(1, NDIM+2) = COS(U1(2)) - eps*a*COS(U1(2) + phi)
  DBC(2, 3) = 1; DBC(2, NDIM+1) = -1
  DBC(3, 4) = 1; DBC(3, NDIM+2) = -1
  DBC(4, NDIM+3) = 1
  DBC(5, 5) = 1; DBC(5, NDIM+3) = -1
  DBC(6, 6) = 1; DBC(6, NDIM+4) = -1
  DBC(7, NDIM+5) = 1
  DBC(8, 1) = 1; DBC(8, NDIM+5) = -1
  DBC(9, 2) = 1; DBC(9, NDIM+6) = -1
  DBC(10, 6) = COS(U0(6)) + eps*a*COS(U0(6) + phi)
  IF (IJAC == 1) RETURN

  DBC(1:NBC, 2*NDIM+1:2*NDIM+6) = 0
  DBC(1, 2*NDIM+1) = -(1 + a*SIN(U1(2) + phi))
  DBC(1, 2*NDIM+2) = -eps*a*COS(U1(2) + phi)
  DBC(1, 2*NDIM+3) = -eps*SIN(U1(2) + phi)
  DBC(10, 2*NDIM+1) = 1 + a*SIN(U0(6) + phi)
  DBC(10, 2*NDIM+2) = eps*a*COS(U0(6) + phi)
  DBC(10, 2*NDIM+3) = eps*SIN(U0(6) + phi)
END SUBROUTINE BCND

SUBROUTINE STPNT(NDIM,U,PAR,T)
  ! the start orbit comes from the data file written by the run script
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM
  DOUBLE PRECISION, INTENT(INOUT) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(IN) :: T
END SUBROUTINE STPNT

SUBROUTINE ICND
END SUBROUTINE ICND

SUBROUTINE FOPT
END SUBROUTINE FOPT

SUBROUTINE PVLS
END SUBROUTINE PVLS
